# Struct2Hair service image: the API (uvicorn) or a worker, chosen by the command.
#   docker build -t struct2hair .
#   docker run -p 8000:8000 -e STRUCT2HAIR_API_KEYS=... struct2hair            # API + 1 worker
#   docker run struct2hair struct2hair worker                                  # a worker alone
FROM python:3.11-slim-bookworm

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    STRUCT2HAIR_DATA_DIR=/data

# Runtime libraries of OpenCV, mediapipe and dlib wheels; npm for the demo page's three.js.
RUN apt-get update \
 && apt-get install -y --no-install-recommends libgl1 libglib2.0-0 libgomp1 nodejs npm \
 && rm -rf /var/lib/apt/lists/*

WORKDIR /app
COPY pyproject.toml README.md ./
COPY struct2hair ./struct2hair
COPY service ./service
COPY worker ./worker
COPY db ./db
# three.js from the npm registry first, so that `pip install .` packages it with the
# demo page (package-data "static/**/*"); no CDN at run time.
RUN cd service/static && npm ci --no-audit --no-fund \
 && cd /app && pip install . \
 && useradd --create-home --uid 10001 struct2hair \
 && mkdir -p /data && chown struct2hair /data

USER struct2hair
VOLUME ["/data"]
EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=5s CMD python -c "import urllib.request, sys; urllib.request.urlopen('http://127.0.0.1:8000/healthz')" || exit 1
CMD ["struct2hair", "serve", "--host", "0.0.0.0", "--port", "8000", "--workers", "1"]
