"""``python -m core.tools.evaluate``: the paper's metrics (reference §5.2, §7.7) for one checkpoint
on our data (core.eval.paper), written to ``--out`` (docs/RESULTS.md) and ``--json``
(docs/results.json)."""

from __future__ import annotations

import sys

from ..eval import command, paper


def main(argv=None) -> int:
    args = paper.parse_args(argv)
    result = paper.run(args)
    command.write(result, paper.build_report(result), args.out, args.json)
    print(f"wrote {args.out} and {args.json} in {result.wall_seconds / 60:.1f} min", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
