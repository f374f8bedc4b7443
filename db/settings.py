"""Settings of the API nodes and the workers, read from the environment (pydantic-settings).

One module shared by ``service/``, ``worker/`` and the Alembic migrations, so that none
of them imports another for its configuration. Every setting is ``STRUCT2HAIR_<NAME>``
(``DATABASE_URL`` is also accepted without the prefix, the convention of most hosting
platforms). Lists are comma-separated.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Annotated

from pydantic import AliasChoices, Field, field_validator, model_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

__all__ = ["Settings", "get_settings", "default_database_url", "parse_duration",
           "PARENT_PID_VARIABLE"]

#: Set by ``struct2hair serve`` for its workers to its pid: a worker whose parent is gone
#: exits (``worker.shutdown.die_with_parent``).
PARENT_PID_VARIABLE = "STRUCT2HAIR_PARENT_PID"

CommaList = Annotated[list[str], NoDecode]
_UNITS = {"s": 1.0, "m": 60.0, "h": 3600.0, "d": 86400.0}


def parse_duration(value) -> float:
    """Seconds of a duration given as a number of seconds or ``<number><s|m|h|d>``.

    Examples
    --------
    >>> parse_duration("7d"), parse_duration("90"), parse_duration(1.5)
    (604800.0, 90.0, 1.5)
    """
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    text = str(value).strip().lower()
    unit = _UNITS.get(text[-1:]) if text else None
    number = text[:-1] if unit is not None else text
    try:
        seconds = float(number) * (unit or 1.0)
    except ValueError:
        raise ValueError(f"{value!r} is not a duration (seconds, or a number followed by "
                         "s, m, h or d)") from None
    return seconds


def default_database_url() -> str:
    """The embedded default: a SQLite file (WAL mode) under the data directory."""
    from struct2hair.paths import data_dir

    return f"sqlite:///{Path(data_dir()) / 'service.db'}"


class Settings(BaseSettings):
    """Configuration of the API nodes and the workers (one set for both).

    Examples
    --------
    >>> Settings(api_keys="a,b", admin_keys="").api_keys
    ['a', 'b']
    """

    model_config = SettingsConfigDict(env_prefix="STRUCT2HAIR_", extra="ignore")

    database_url: str = Field(
        default_factory=default_database_url,
        validation_alias=AliasChoices("STRUCT2HAIR_DATABASE_URL", "DATABASE_URL", "database_url"),
        description="SQLAlchemy URL: sqlite:///path.db or postgresql+psycopg://user@host/db.",
    )
    api_keys: CommaList = Field(
        default_factory=list,
        description="User API keys, each ``KEY`` or ``tenant:KEY`` (the tenant owns its jobs).")
    admin_keys: CommaList = Field(
        default_factory=list, description="Admin API keys (``KEY`` or ``name:KEY``): see all.")
    max_upload_bytes: int = Field(20 * 1024 * 1024, gt=0, description="Largest request body.")
    max_pixels: int = Field(16_000_000, gt=0, description="Largest decoded portrait (w*h).")
    lease_seconds: float = Field(30.0, gt=0, description="Job lease; renewed by heartbeats.")
    heartbeat_seconds: float | None = Field(
        None, gt=0, description="Heartbeat period (default: a third of the lease)."
    )
    poll_seconds: float = Field(0.5, gt=0, description="Idle worker's queue poll period.")
    max_attempts: int = Field(3, ge=1, description="Runs of a job before it ends failed.")
    retry_backoff_seconds: float = Field(2.0, ge=0, description="First retry delay (doubles).")
    worker_stale_seconds: float = Field(
        60.0, gt=0, description="/readyz needs a worker heartbeat younger than this."
    )
    callback_allowed_hosts: CommaList = Field(
        default_factory=list, description="Hosts that callback_url may name (none: no callbacks)."
    )
    callback_secret: str = Field("", description="HMAC-SHA256 key of callback signatures.")
    callback_attempts: int = Field(4, ge=1, description="Tries of one callback delivery.")
    callback_backoff_seconds: float = Field(0.5, ge=0, description="First callback retry delay.")
    chs_seed_path: str = Field(
        "", description="CHS .npz seeding an empty index (default: default_chs_database())."
    )
    head_dir: str = Field("", description="User head directory (default: the standard head).")
    log_level: str = Field("INFO", description="Logging level of the JSON logs.")
    upload_ttl: float = Field(
        86400.0, gt=0, description="Seconds (or 30m, 24h, 7d) a portrait, trimap or mask is "
        "kept: a job still unfinished after this long ends failed (upload_expired).")
    result_ttl: float = Field(
        7 * 86400.0, gt=0, description="Seconds (or 7d...) a finished job and its results "
        "are kept after it ended; then the purge erases them.")
    purge_seconds: float = Field(300.0, gt=0, description="Period of the retention purge.")
    max_active_jobs: int = Field(
        20, ge=1, description="Queued or running jobs one tenant may have (then 429).")
    max_submissions_per_minute: int = Field(
        60, ge=1, description="Jobs one tenant may submit per rolling minute (then 429).")
    shutdown_grace_seconds: float = Field(
        8.0, gt=0, description="After SIGTERM, a worker still inside a stage this long "
        "hands its job back and exits; serve kills workers slower than this.")

    @field_validator("upload_ttl", "result_ttl", "purge_seconds", mode="before")
    @classmethod
    def _duration(cls, value):
        return parse_duration(value)

    @field_validator("api_keys", "admin_keys", "callback_allowed_hosts", mode="before")
    @classmethod
    def _split_commas(cls, value):
        if isinstance(value, str):
            return [item.strip() for item in value.split(",") if item.strip()]
        return value

    @model_validator(mode="after")
    def _heartbeat_inside_lease(self):
        if self.heartbeat_seconds is not None and self.heartbeat_seconds >= self.lease_seconds:
            raise ValueError(f"heartbeat_seconds ({self.heartbeat_seconds}) must be shorter "
                             f"than lease_seconds ({self.lease_seconds}), or leases expire")
        return self

    @property
    def heartbeat_period(self) -> float:
        return self.heartbeat_seconds or self.lease_seconds / 3.0


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    """The process's settings (read once from the environment).

    Raises
    ------
    InputError
        If an environment variable holds an invalid value (named in the message).
    """
    from pydantic import ValidationError

    from struct2hair.errors import InputError

    try:
        return Settings()
    except ValidationError as exc:
        problems = "; ".join(f"STRUCT2HAIR_{'.'.join(map(str, e['loc'])).upper() or 'SETTINGS'}"
                             f": {e['msg']}" for e in exc.errors())
        raise InputError(f"invalid service settings: {problems}") from None
