"""Core CLI commands: ``head``, ``library build``, ``chs build/info/hsd`` and ``convert``.

Every command is a module-level function; :data:`COMMANDS` and :data:`GROUPS` list them
for struct2hair/cli/__init__.py to register.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ._options import Group, HeadDir, Seed, option


def convert_command(
    source: Annotated[Path, typer.Argument(
        help="Input hair file: .data .hair .glb .obj .usda .usdc")],
    target: Annotated[Path, typer.Argument(
        help="Output hair file; its extension picks the format.")],
    head: option(Path | None, "--head",
                 help="Head directory to include in .glb / .usd* output.") = None,
    color: option(str | None, "--color",
                  help="sRGB hair colour '#rrggbb' (.glb .hair .usd*).") = None,
    # The .glb writer's own settings.
    compact: option(bool, "--compact",
                    help=".glb: simplified (0.3 mm), 16-bit quantised strands.") = False,
    n_strands: option(int | None, "--strands", min=1,
                      help=".glb: keep this many strands (seeded subset).") = None,
    n_points: option(int | None, "--points", min=2,
                     help=".glb: resample every strand to this many points.") = None,
    meshopt: option(bool, "--meshopt",
                    help=".glb: EXT_meshopt_compression through gltfpack.") = False,
) -> None:
    """Convert a hair file between formats (chosen by the file extensions)."""
    from .. import formats

    options = {k: v for k, v in {"compact": compact or None, "n_strands": n_strands,
                                 "n_points": n_points, "meshopt": meshopt or None}.items()
               if v is not None}
    if options and target.suffix.lower() != ".glb":
        from ..errors import InputError

        raise InputError("--compact, --strands, --points and --meshopt are .glb options")
    strands = formats.convert_file(source, target, head_dir=head, color=color, **options)
    typer.echo(f"wrote {target}: {strands.n_strands} strands, {strands.n_points} points")
    if head is not None and target.suffix.lower() not in formats.HEAD_FORMATS:
        typer.echo(f"note: {target.suffix} cannot hold a mesh; the head was not written "
                   f"(use {' or '.join(formats.HEAD_FORMATS)})", err=True)


def head_command(
    out: option(Path, "--out", help="Output folder (created)."),
    roots: option(int, "--roots", help="Number of scalp hair roots (1 to 100000).") = 10000,
    seed: option(int, "--seed", help="Seed of the root sampling.") = 0,
) -> None:
    """Write the procedural standard head: head.obj, roots.npy, root_normals.npy,
    landmarks.npy (68 iBUG points) and landmark_ids.npy."""
    from rich.console import Console

    from ..head import save_head, standard_head

    with Console(stderr=True).status("building the standard head"):
        head = standard_head(n_roots=roots, seed=seed)
        save_head(head, out)
    typer.echo(f"wrote {out}: {len(head.vertices)} vertices, {len(head.faces)} faces, "
               f"{len(head.roots)} roots, 68 landmarks")


def library_build_command(
    out: option(Path, "--out", help="Output folder (created)."),
    count: option(int, "--count", help="Number of hairstyles (1 to 100000).") = 12,
    seed: Seed = 0,
    strands: option(int | None, "--strands",
                    help="Strands per hairstyle (default: all roots).") = None,
    head_dir: HeadDir = None,
) -> None:
    """Grow COUNT hairstyles (families cycling) into OUT as .data files + index.json."""
    from ..head import load_head
    from ..library import build_library

    head = load_head(head_dir) if head_dir is not None else None
    index = build_library(out, count=count, seed=seed, n_strands=strands, head=head,
                          progress=True)
    seconds = sum(entry["seconds"] for entry in index)
    typer.echo(f"wrote {len(index)} hairstyles to {out} ({seconds:.1f} s), "
               f"index in {out / 'index.json'}")


def chs_build_command(
    library: option(Path | None, "--library",
                    help="Folder of USC-HairSalon .data hairstyles; omit to build the "
                         "default database from the procedural library.") = None,
    out: option(Path | None, "--out",
                help="Output .npz (required with --library; default database: cache "
                     "copy).") = None,
    k: option(int, "--k", min=1, help="Centres per hairstyle.") = 50,
    m: option(int, "--m", min=2, help="Maximin representative roots per hairstyle.") = 100,
    seed: Seed = 0,
    jobs: option(int | None,
        "--jobs", min=1, help="Worker processes (default: 1 with --library, 2 for the "
                              "default database).") = None,
    points: option(int, "--points", min=2, help="Points stored per centre.") = 32,
    per_family: option(int | None,
        "--per-family", min=1, help="Default database: hairstyles per family "
                                    "(default chs.DEFAULT_PER_FAMILY, 11).") = None,
    strands: option(int | None,
        "--strands", min=2, help="Default database: strands per hairstyle "
                                 "(default chs.DEFAULT_STRANDS, 1000).") = None,
) -> None:
    """Cluster every hairstyle into k wisp centres and save the CHS database (.npz)."""
    import shutil
    import time

    from .. import chs
    from ..errors import InputError

    t0 = time.perf_counter()
    if library is not None:
        if out is None:
            raise InputError("--out is required with --library")
        db = chs.build_chs_database(library, k=k, m=m, seed=seed, jobs=jobs or 1,
                                    n_points=points, progress=True)
        db.save(out)
    else:
        db = chs.default_chs_database(
            per_family=chs.DEFAULT_PER_FAMILY if per_family is None else per_family,
            n_strands=chs.DEFAULT_STRANDS if strands is None else strands, k=k, m=m,
            seed=seed, jobs=jobs, progress=True)
        if out is not None:
            db.save(out.with_suffix(".tmp"))
            shutil.move(out.with_suffix(".tmp"), out)
    rep = db.size_report()
    where = f" -> {out}" if out is not None else ""
    typer.echo(f"CHS database {db.version}: {rep['centres']} centres from "
               f"{rep['sources']} hairstyles in {time.perf_counter() - t0:.1f} s{where}; "
               f"{rep['stored_bytes'] / 1e6:.2f} MB vs {rep['raw_bytes'] / 1e6:.1f} MB raw "
               f"({rep['ratio']:.0f}x smaller)")


def chs_info_command(
    path: Annotated[Path, typer.Argument(help="CHS database .npz")],
) -> None:
    """Print the version, size and sources of a CHS database."""
    import json

    from ..chs import CHSDatabase

    db = CHSDatabase.load(path)
    rep = db.size_report()
    info = {"version": db.version, **rep, "points_per_centre": db.n_points,
            "sources": db.sources.tolist()[:20],
            "options": {k_: db.meta.get(k_) for k_ in ("k", "m", "b", "seed", "step")}}
    typer.echo(json.dumps(info, indent=2))


def chs_hsd_command(
    path: Annotated[Path, typer.Argument(help="CHS database .npz")],
    source: Annotated[str, typer.Argument(help="Hairstyle id in the database")],
    out: option(Path, "--out", help="Output HSD .json"),
) -> None:
    """Export a library hairstyle's HSD (its critical hair shape centres) as JSON."""
    from ..chs import CHSDatabase
    from ..hsd import hsd_from_chs

    hsd = hsd_from_chs(CHSDatabase.load(path), source)
    hsd.save(out)
    typer.echo(f"wrote {out}: {len(hsd)} strokes of {source}")


#: The top-level commands of this area, by name.
COMMANDS = {"convert": convert_command, "head": head_command}

#: Its command groups: ``struct2hair library build`` and ``struct2hair chs build/info/hsd``.
GROUPS = {
    "library": Group("The procedural hairstyle library.", {"build": library_build_command}),
    "chs": Group("Critical hair shape (CHS) database: build, inspect, export.",
                 {"build": chs_build_command, "info": chs_info_command,
                  "hsd": chs_hsd_command}),
}
