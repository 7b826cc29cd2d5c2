"""``python -m core.tools.control_eval``: how closely generated people follow a pelvis path, and what
it costs (core.eval.control), written to ``--out`` (docs/CONTROL.md) and ``--json``
(docs/control.json)."""

from __future__ import annotations

import sys

from ..eval import command, control


def main(argv=None) -> int:
    args = control.parse_args(argv)
    result = control.run(args)
    report = control.build_report(result)
    command.write(result, report, args.out, args.json)
    print(report)
    print(f"wrote {args.out} and {args.json} in {result.wall_seconds / 60:.1f} min", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
