"""Alembic migrations of the service database (a package so that installs ship it)."""
