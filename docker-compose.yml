# API + scalable workers + PostgreSQL:
#   STRUCT2HAIR_API_KEYS=... STRUCT2HAIR_ADMIN_KEYS=... docker compose up --scale worker=4
services:
  postgres:
    image: postgres:15
    environment:
      POSTGRES_USER: struct2hair
      POSTGRES_PASSWORD: struct2hair
      POSTGRES_DB: struct2hair
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U struct2hair -d struct2hair"]
      interval: 5s
      timeout: 3s
      retries: 20

  api:
    build: .
    # The API alone: workers run in their own service below (--workers 0).
    command: ["struct2hair", "serve", "--host", "0.0.0.0", "--port", "8000", "--workers", "0"]
    environment: &env
      DATABASE_URL: postgresql+psycopg://struct2hair:struct2hair@postgres:5432/struct2hair
      STRUCT2HAIR_API_KEYS: ${STRUCT2HAIR_API_KEYS:?set STRUCT2HAIR_API_KEYS}
      STRUCT2HAIR_ADMIN_KEYS: ${STRUCT2HAIR_ADMIN_KEYS:?set STRUCT2HAIR_ADMIN_KEYS}
      STRUCT2HAIR_CALLBACK_ALLOWED_HOSTS: ${STRUCT2HAIR_CALLBACK_ALLOWED_HOSTS:-}
      STRUCT2HAIR_CALLBACK_SECRET: ${STRUCT2HAIR_CALLBACK_SECRET:-}
      STRUCT2HAIR_DATA_DIR: /data
    volumes:
      - data:/data   # cache of the default CHS build (the index itself is in PostgreSQL)
    ports:
      - "8000:8000"
    depends_on:
      postgres:
        condition: service_healthy

  worker:
    build: .
    command: ["struct2hair", "worker"]
    environment: *env
    volumes:
      - data:/data
    stop_grace_period: 2m   # SIGTERM: the worker hands its job back between two stages
    depends_on:
      postgres:
        condition: service_healthy

volumes:
  pgdata:
  data:
