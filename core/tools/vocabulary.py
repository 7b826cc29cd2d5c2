"""``python -m core.tools.vocabulary``: what a checkpoint knows, and the threshold that flags the rest.

    python -m core.tools.vocabulary list [--checkpoint FILE]
    python -m core.tools.vocabulary build --cache cache/dataset --checkpoint FILE   # writes it in
    python -m core.tools.vocabulary rates [--checkpoint FILE]

``build`` groups the cache's training clips into actions (core.data.vocabulary), calibrates the
threshold on core.eval.vocabulary_prompts' calibration lists and writes both into the checkpoint's
JSON (the weights are not touched); ``rates`` reports both lists' flag rates, calibration and
held-out, as JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from .. import vocabulary as vocab
from ..eval import vocabulary_prompts as prompts
from ..generate import default_checkpoint
from ..model.checkpoint import paths


def rates(vocabulary: vocab.Vocabulary, encoder) -> dict:
    """Flag rates of both lists, on the prompts the threshold was chosen on and on the held-out ones."""
    out = {"threshold": vocabulary.threshold}
    for name, unknown, known in (
        ("calibration", prompts.CALIBRATION_UNKNOWN, prompts.CALIBRATION_KNOWN),
        ("held_out", prompts.HELD_OUT_UNKNOWN, prompts.HELD_OUT_KNOWN),
    ):
        flagged_unknown, flagged_known = vocab.flag_rates(vocabulary, encoder, unknown, known)
        out[name] = {
            "unknown_prompts": len(unknown),
            "unknown_flagged": round(flagged_unknown, 3),
            "known_prompts": len(known),
            "known_flagged": round(flagged_known, 3),
        }
    return out


def write_into(checkpoint, vocabulary: vocab.Vocabulary) -> Path:
    """Put ``vocabulary`` into the checkpoint's JSON, replacing the file whole (temp and rename)."""
    config = paths(checkpoint)[1]
    header = json.loads(config.read_text(encoding="utf-8"))
    header.setdefault("metadata", {})["vocabulary"] = vocabulary.to_json()
    tmp = config.with_name(config.name + ".tmp")
    tmp.write_text(json.dumps(header, indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, config)
    return config


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m core.tools.vocabulary", description=__doc__.split("\n", 1)[0]
    )
    parser.add_argument("command", choices=("list", "build", "rates"))
    parser.add_argument("--checkpoint", type=Path, default=None, help="default: the embedded model")
    parser.add_argument("--cache", type=Path, default=Path("cache/dataset"), help="for build")
    args = parser.parse_args(argv)
    checkpoint = args.checkpoint or default_checkpoint()
    if args.command == "list":
        for action in vocab.of_checkpoint(checkpoint).actions:
            print(action.line())
        return 0

    from ..text import get_encoder

    encoder = get_encoder()
    if args.command == "build":
        from ..data.cache import Manifest
        from ..data.vocabulary import from_manifest

        vocabulary = from_manifest(Manifest.load(args.cache / "manifest.json"))
        vocab.calibrate(vocabulary, encoder, prompts.CALIBRATION_UNKNOWN, prompts.CALIBRATION_KNOWN)
        print(f"wrote {len(vocabulary)} actions into {write_into(checkpoint, vocabulary)}", file=sys.stderr)
    else:
        vocabulary = vocab.of_checkpoint(checkpoint)
    print(json.dumps(rates(vocabulary, encoder), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
