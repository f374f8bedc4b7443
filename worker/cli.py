"""``struct2hair worker``: one worker process claiming jobs from the database queue.

The command reaches the ``struct2hair`` command line through the ``struct2hair.cli``
entry-point group declared in ``pyproject.toml``, so that the library never imports the
worker (dependencies point one way, see ``docs/ARCHITECTURE.md``).
"""

from __future__ import annotations

import typer

__all__ = ["app", "worker"]

#: A one-command Typer app: the object the ``worker`` entry point names.
app = typer.Typer(add_completion=False, pretty_exceptions_enable=False)


@app.command("worker")
def worker(
    max_jobs: int | None = typer.Option(
        None, "--max-jobs", min=1, help="Exit after this many successful jobs."),
    exit_when_idle: bool = typer.Option(
        False, "--exit-when-idle", help="Exit when the queue is empty."),
) -> None:
    """Run one worker: claim jobs from the database queue until SIGTERM."""
    from .runner import run_worker

    run_worker(max_jobs=max_jobs, exit_when_idle=exit_when_idle)
