"""``python -m core.tools.data build|stats|measure-skeleton|pack|unpack``: the dataset cache from the
command line."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from ..data.cache import Manifest

REPO = Path(__file__).resolve().parents[2]
DEFAULT_DATA = REPO.parent / "shared" / "data"
DEFAULT_CACHE = REPO / "cache" / "dataset"


class ProgressBar:
    """A one-line progress bar on stderr, timed from the first call."""

    def __init__(self, width: int = 30):
        self.width, self.start = width, None

    def __call__(self, done: int, total: int) -> None:
        self.start = self.start or time.time()
        width = self.width
        filled = int(width * done / max(total, 1))
        rate = done / max(time.time() - self.start, 1e-6)
        eta = (total - done) / max(rate, 1e-6)
        sys.stderr.write(
            f"\r[{'#' * filled}{'.' * (width - filled)}] {done}/{total} clips  {rate:.1f}/s  eta {eta:.0f}s"
        )
        if done == total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def print_statistics(manifest: Manifest) -> None:
    stats = manifest.statistics
    print(f"{'source':<16}{'split':<7}{'clips':>7}{'frames':>10}{'minutes':>9}")
    for source, splits in stats.items():
        for split, row in splits.items():
            if "pairs" in row:
                print(f"{source:<16}{split:<7}{row['pairs']:>7}  pairs composed from real clips")
            else:
                print(f"{source:<16}{split:<7}{row['clips']:>7}{row['frames']:>10}{row['minutes']:>9.1f}")
    if manifest.failures:
        print(f"{len(manifest.failures)} files were left out:")
        for clip_id, why in manifest.failures.items():
            print(f"  {clip_id}: {why}")
    if manifest.warnings:
        print(f"{len(manifest.warnings)} clips were kept with a warning:")
        for clip_id, why in manifest.warnings.items():
            print(f"  {clip_id}: {why}")
    print(f"build time {manifest.build_seconds} s")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m core.tools.data", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    b = sub.add_parser("build", help="read the BVH sources and write (or resume) the cache")
    b.add_argument("--data", type=Path, default=DEFAULT_DATA, help="the shared data folder (../shared/data)")
    b.add_argument("--folder", type=Path, help="instead, any folder of .bvh/.bvh.gz files of your own")
    b.add_argument(
        "--interhuman", type=Path, help="instead (or with --folder), an InterHuman root (either layout)"
    )
    b.add_argument(
        "--licence",
        default="as given by the user",
        help="licence recorded for --folder and --interhuman clips",
    )
    b.add_argument(
        "--frame-time",
        type=float,
        help="--folder: seconds a frame for every file, instead of their headers (a <name>.json beside "
        'a file, {"frame_time": ...}, sets one file\'s)',
    )
    b.add_argument("--out", type=Path, default=DEFAULT_CACHE)
    b.add_argument("--workers", type=int, default=2)
    b.add_argument("--synthetic-pairs", type=int, default=3000)
    s = sub.add_parser("stats", help="print the statistics of an existing cache")
    s.add_argument("--out", type=Path, default=DEFAULT_CACHE)
    m = sub.add_parser("measure-skeleton", help="median bone lengths of the mapped Bandai-Namco skeleton")
    m.add_argument("--data", type=Path, default=DEFAULT_DATA)
    m.add_argument("--clips", type=int, default=200)
    k = sub.add_parser("pack", help="a compact copy of the cache (positions, manifest, caption vectors)")
    k.add_argument("--cache", type=Path, default=DEFAULT_CACHE)
    k.add_argument("--out", type=Path, required=True)
    k.add_argument("--splits", nargs="+", help="only these splits' clips (default: all)")
    u = sub.add_parser("unpack", help="rebuild a cache from `pack`'s output")
    u.add_argument("packed", type=Path)
    u.add_argument("--out", type=Path, default=DEFAULT_CACHE)
    args = parser.parse_args(argv)

    if args.command in ("pack", "unpack"):
        from ..data import pack

        if args.command == "unpack":
            manifest = pack.unpack(args.packed, args.out)
            print(f"unpacked {len(manifest.clips)} clips into {args.out}")
            return 0
        if not (args.cache / "manifest.json").exists():
            print(f"error: no cache at {args.cache}: build it first", file=sys.stderr)
            return 2
        pack.pack(args.cache, args.out, tuple(args.splits) if args.splits else None)
        from ..text import EmbeddingTable, get_encoder

        texts = pack.training_texts(args.cache)
        EmbeddingTable.save(args.out / "texts.safetensors", texts, get_encoder())
        size = sum(f.stat().st_size for f in args.out.iterdir())
        print(f"packed {args.cache} into {args.out}: {size / 1e6:.1f} MB, {len(texts)} caption vectors")
        return 0

    from ..data import build, sources

    if args.command == "build":
        if args.frame_time is not None and not (0 < args.frame_time < 1):
            print(f"error: --frame-time is seconds a frame (0..1), not {args.frame_time}", file=sys.stderr)
            return 2
        if args.folder or args.interhuman:
            try:
                raws = (
                    sources.folder_source(args.folder, args.licence, args.frame_time) if args.folder else []
                )
                if args.interhuman:
                    raws += sources.interhuman_source(args.interhuman, args.licence)
            except (ValueError, FileNotFoundError) as exc:
                print(f"error: {exc}", file=sys.stderr)
                return 2
        else:
            if not args.data.is_dir():
                print(f"error: no data folder at {args.data} (pass --data or --folder)", file=sys.stderr)
                return 2
            raws = sources.shared_sources(args.data)
        if not raws:
            print("error: no BVH files found", file=sys.stderr)
            return 2
        try:
            manifest = build.build(raws, args.out, args.workers, args.synthetic_pairs, progress=ProgressBar())
        except build.BuildError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
        print_statistics(manifest)
        size = sum(f.stat().st_size for f in args.out.glob("*") if f.is_file())
        print(f"cache {args.out} ({size / 1e6:.1f} MB)")
    elif args.command == "stats":
        print_statistics(Manifest.load(args.out / "manifest.json"))
    else:
        from .. import motion, skeleton

        raws = sources.bandai_source(args.data / "bandai-namco")[:: max(1, 2974 // args.clips)]
        offsets = [motion.fit_offsets(build.load_positions(r.path)) for r in raws]
        med = np.median(np.stack(offsets), axis=0)
        # Symmetrise: left and right bones share one length and mirrored directions.
        mirrored = med[list(skeleton.MIRROR_INDEX)] * [-1, 1, 1]
        sym = (med + mirrored) / 2
        print(f"# median over {len(raws)} Bandai-Namco clips, symmetrised, metres")
        for name, row in zip(skeleton.JOINT_NAMES, sym, strict=True):
            print(f"        [{row[0]:.4f}, {row[1]:.4f}, {row[2]:.4f}],  # {name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
