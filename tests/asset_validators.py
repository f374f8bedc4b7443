"""Run the engines' own checkers on the assets the suite writes.

* glTF: the Khronos glTF-Validator (npm ``gltf-validator``, pinned in
  ``tools/package.json``, installed by ``scripts/setup``) through
  ``tools/validate_gltf.mjs``: 0 errors and 0 warnings.
* USD: usd-core's ``UsdValidation`` registry (every validator it loads): no errors.

Without node or the npm package the glTF check is skipped with a reason, except under
CI (``CI=true``), where a missing validator fails the run.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GLTF_SCRIPT = ROOT / "tools" / "validate_gltf.mjs"
GLTF_PACKAGE = ROOT / "tools" / "node_modules" / "gltf-validator"


def gltf_validator_missing() -> str | None:
    """Why the glTF validator cannot run here, or None when it can."""
    if shutil.which("node") is None:
        return "node is not installed (run scripts/setup)"
    if not GLTF_PACKAGE.is_dir():
        return "tools/node_modules/gltf-validator is missing (run scripts/setup)"
    return None


def in_ci() -> bool:
    return os.environ.get("CI", "").lower() in ("1", "true", "yes")


def validate_glb(paths) -> list[dict]:
    """glTF-Validator reports ``{file, errors, warnings, infos, messages}`` per file."""
    paths = [str(p) for p in paths]
    reports = []
    for start in range(0, len(paths), 50):  # keep the command line short
        done = subprocess.run(["node", str(GLTF_SCRIPT), *paths[start:start + 50]],
                              capture_output=True, text=True, timeout=600, check=False)
        lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
        if not lines and done.returncode:
            raise RuntimeError(f"glTF validator failed: {done.stderr.strip()[:500]}")
        reports.extend(json.loads(line) for line in lines)
    return reports


def validate_usd(path) -> list[str]:
    """Error messages of usd-core's validators for one stage (empty when it passes)."""
    from pxr import Usd, UsdValidation

    registry = UsdValidation.ValidationRegistry()
    context = UsdValidation.ValidationContext(registry.GetOrLoadAllValidators())
    stage = Usd.Stage.Open(str(path))
    return [f"{e.GetName()}: {e.GetMessage()}" for e in context.Validate(stage)
            if e.GetType() == UsdValidation.ValidationErrorType.Error]
