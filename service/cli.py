"""``struct2hair serve``: the REST API (uvicorn) and N worker processes, stopped together.

The command lives here, beside what it starts, and reaches the ``struct2hair`` command line
through the ``struct2hair.cli`` entry-point group declared in ``pyproject.toml``: the library
never imports the service (dependencies point one way, see ``docs/ARCHITECTURE.md``).
"""

from __future__ import annotations

import typer

__all__ = ["app", "serve"]

#: A one-command Typer app: the object the ``serve`` entry point names.
app = typer.Typer(add_completion=False, pretty_exceptions_enable=False)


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
    from .supervisor import run_service

    run_service(host=host, port=port, n_workers=workers)
