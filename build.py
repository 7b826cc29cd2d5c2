"""Build the installable Blender extension: dist/freemotion-<version>.zip.

The zip is one package, as Blender extensions must be: the files of ``freemotion_blender/`` at its
root, ``core/`` copied in beside them (so it imports as ``<extension>.core``; see
``freemotion_blender/_core.py``), the embedded checkpoint under ``core/weights/``, and
``addon_manifest.toml`` written as ``blender_manifest.toml``. Only what the add-on runs goes in:
tests, caches, the command-line tools (``core/tools``), evaluation (``core/eval``), the dataset
builders (``core/data``) and the modules only they use stay out.

The build is deterministic: entries sorted, fixed timestamps and permissions, fixed compression,
so the same tree always gives the same bytes.

    python build.py [--out DIR]
"""

from __future__ import annotations

import argparse
import sys
import tomllib
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent
ADDON = ROOT / "freemotion_blender"
CORE = ROOT / "core"
MANIFEST = ROOT / "addon_manifest.toml"
MANIFEST_NAME = "blender_manifest.toml"

EXCLUDED_DIRS = {"__pycache__", "tests", ".pytest_cache", ".ruff_cache", ".mypy_cache", "cache"}
EXCLUDED_SUFFIXES = {".pyc", ".pyo", ".orig", ".rej", ".swp"}
# The evaluator's weights serve `python -m core.tools.evaluate`, never the add-on.
EXCLUDED_NAMES = {MANIFEST_NAME, "evaluator.safetensors", "evaluator.json", "EVALUATOR_CARD.md"}
# Parts of core the add-on never imports (tests/test_addon_install.py checks that the zip's imports
# all resolve inside it).
EXCLUDED_CORE = {
    "tools",
    "eval",
    "data",
    "training.py",
    "training_state.py",
    "gestures.py",
    "integrity.py",
    "provenance.py",
    "flops.py",
}
ZIP_DATE = (1980, 1, 1, 0, 0, 0)


def manifest() -> dict:
    with open(MANIFEST, "rb") as f:
        return tomllib.load(f)


def _files(folder: Path) -> list[Path]:
    out = []
    for path in folder.rglob("*"):
        rel = path.relative_to(folder)
        if any(part in EXCLUDED_DIRS or part.startswith(".") for part in rel.parts[:-1]):
            continue
        if (
            path.is_file()
            and not path.name.startswith(".")
            and path.name not in EXCLUDED_NAMES
            and path.suffix not in EXCLUDED_SUFFIXES
        ):
            out.append(path)
    return out


def entries() -> dict[str, Path | bytes]:
    """Archive name -> source file (or bytes) of everything that goes into the zip."""
    if (ADDON / "core").exists():
        raise SystemExit(f"{ADDON / 'core'} exists: core is copied in by the build, remove it from the tree")
    out: dict[str, Path | bytes] = {}
    for path in _files(ADDON):
        out[path.relative_to(ADDON).as_posix()] = path
    for path in _files(CORE):
        rel = path.relative_to(CORE)
        if rel.parts[0] not in EXCLUDED_CORE:
            out["core/" + rel.as_posix()] = path
    out[MANIFEST_NAME] = MANIFEST.read_bytes()
    return out


def build(out_dir: Path | None = None) -> Path:
    """Write the extension zip and return its path."""
    data = manifest()
    out_dir = Path(out_dir) if out_dir is not None else ROOT / "dist"
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / f"{data['id']}-{data['version']}.zip"
    tmp = target.with_suffix(".zip.tmp")
    with zipfile.ZipFile(tmp, "w") as zf:
        for name, source in sorted(entries().items()):
            payload = source if isinstance(source, bytes) else source.read_bytes()
            info = zipfile.ZipInfo(name, date_time=ZIP_DATE)
            info.create_system = 3  # Unix, so the permission bits below are honoured everywhere
            info.external_attr = 0o644 << 16
            info.compress_type = zipfile.ZIP_DEFLATED
            zf.writestr(info, payload, compresslevel=9)
    tmp.replace(target)
    return target


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, help="output folder (default: dist/)")
    args = parser.parse_args(argv)
    path = build(args.out)
    print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
