"""Service commands: ``serve`` (API + embedded workers) and ``worker`` (one worker alone)."""

from __future__ import annotations

import typer


def register(app: typer.Typer) -> None:
    """Add this area's commands to the main app."""

    @app.command("serve")
    def serve(
        host: str = typer.Option("127.0.0.1", "--host", help="Interface to listen on."),
        port: int = typer.Option(8000, "--port", min=1, max=65535, help="TCP port."),
        workers: int = typer.Option(
            1, "--workers", min=0, max=64,
            help="Worker processes started beside the API (0: run `struct2hair worker` "
                 "elsewhere)."),
    ) -> None:
        """Run the REST API (uvicorn) and N worker processes, stopped together."""
        from service.supervisor import run_service

        run_service(host=host, port=port, n_workers=workers)

    @app.command("worker")
    def worker(
        max_jobs: int | None = typer.Option(
            None, "--max-jobs", min=1, help="Exit after this many successful jobs."),
        exit_when_idle: bool = typer.Option(
            False, "--exit-when-idle", help="Exit when the queue is empty."),
    ) -> None:
        """Run one worker: claim jobs from the database queue until SIGTERM."""
        from worker.runner import run_worker

        run_worker(max_jobs=max_jobs, exit_when_idle=exit_when_idle)
