"""docs/LIBRARY.md is written from measured figures: every row and rate of the report appears."""

from __future__ import annotations

from core.tools import library_eval


def _row(label, minutes, passed):
    return {
        "label": label,
        "minutes": minutes,
        "judged": {
            "actions": {
                "dribble": {
                    "a person dribbles": {"passed": passed, "seeds": 3},
                    "bounces": {"passed": 0, "seeds": 3},
                }
            },
            "gestures": {"walk": {"passed": 3, "seeds": 3}, "bow": {"passed": 2, "seeds": 3}},
        },
    }


def test_markdown_holds_every_measured_figure(tmp_path):
    part = {"unknown_prompts": 42, "unknown_flagged": 0.976, "known_prompts": 40, "known_flagged": 0.05}
    report = {
        "flags": {"threshold": -0.01, "calibration": part, "held_out": {**part, "unknown_flagged": 0.95}},
        "library": {"clips": 25, "minutes": 3.1, "actions": {"dribble": 10}},
        "teach_command": "teach --minutes 28",
        "cpu": "a test CPU",
        "steps": 50,
        "rows": [_row("base", 0.0, 0), _row("taught", 28.0, 2)],
        "fid": {
            "base": {"fid": "73.5 ± 4.3", "top3": "0.823 ± 0.022", "fid_mean": 73.5, "skating": 0.115},
            "taught": {"fid": "80.1 ± 3.0", "top3": "0.800 ± 0.020", "fid_mean": 80.1, "skating": 0.12},
        },
        "notes": "A finding.",
    }
    out = tmp_path / "LIBRARY.md"
    library_eval.write_markdown(report, out)
    text = out.read_text()
    assert "| calibration (42 + 40) | 97.6 % | 5.0 % |" in text
    assert "| held-out (42 + 40) | 95.0 % | 5.0 % |" in text
    assert "| base | 0 | 0/3 | 0/3 | 5/6 |" in text and "| taught | 28 | 2/3 | 0/3 | 5/6 |" in text
    assert "| taught | 3/3 | 2/3 |" in text
    assert (
        "FID taught / base: 1.090" in text and "a test CPU" in text and text.rstrip().endswith("A finding.")
    )
