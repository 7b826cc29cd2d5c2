"""``python -m core.tools.cmu_library --out runs/library``: the 25-clip test library of docs/LIBRARY.md,
cut out of ../shared/data/cmu in the layout a studio keeps (``Dribble/Dribble_Forward_01.bvh.gz``,
``Swordplay/swordplay_01.bvh.gz``, ``Ballet/Ballet_01.bvh.gz``): links to the data, never copies
(the data stays out of the repository)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
TAKES = {
    "006_02": "Dribble/Dribble_Forward_01",
    "006_03": "Dribble/Dribble_Forward_02",
    "006_04": "Dribble/Dribble_Forward_03",
    "006_05": "Dribble/Dribble_Forward_04",
    "006_06": "Dribble/Dribble_Backward_01",
    "006_07": "Dribble/Dribble_Backward_02",
    "006_08": "Dribble/Dribble_Sideways_01",
    "006_09": "Dribble/Dribble_Sideways_02",
    "006_10": "Dribble/Dribble_TurnLeft_01",
    "006_11": "Dribble/Dribble_TurnRight_01",
    "002_07": "Swordplay/swordplay_01",
    "002_08": "Swordplay/swordplay_02",
    "002_09": "Swordplay/swordplay_03",
    **{f"005_{t:02d}": f"Ballet/Ballet_{t - 1:02d}" for t in range(2, 14)},
}


def cut(out: Path, data: Path) -> list[Path]:
    made = []
    for take, name in TAKES.items():
        src = data / "subjects" / take[:3] / f"{take}.bvh.gz"
        if not src.is_file():
            raise SystemExit(f"{src} not found: give --data, the folder holding CMU's subjects/")
        link = out / f"{name}.bvh.gz"
        link.parent.mkdir(parents=True, exist_ok=True)
        if not link.exists():
            link.symlink_to(src.resolve())
        made.append(link)
    return made


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m core.tools.cmu_library", description=__doc__.split("\n")[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data" / "cmu")
    args = p.parse_args(argv)
    print(f"{len(cut(args.out, args.data))} takes under {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
