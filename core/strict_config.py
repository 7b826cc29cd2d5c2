"""Strict reading of a config dataclass from a checkpoint's JSON: every field present and no other.

A config of another version is then caught when it is read, not later as a shape mismatch or a
silently different default. ``later`` names fields added after checkpoints were first written: they
may be missing (older files) and then take their defaults.
"""

from __future__ import annotations

from dataclasses import fields


def strict_fields(cls, d: dict, what: str, later: tuple[str, ...] = ()) -> dict:
    """``d`` checked against the fields of dataclass ``cls`` (a ValueError names what differs)."""
    names = {f.name for f in fields(cls)}
    missing, unknown = sorted(names - set(d) - set(later)), sorted(set(d) - names)
    if missing or unknown:
        raise ValueError(f"{what} does not match: missing {missing}, unknown {unknown}")
    return dict(d)
