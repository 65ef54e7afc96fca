"""Integrity of files loaded from disk: a sha256 recorded when a file is written, verified
before it is used, and errors that name the file and the command that makes a good one.

Used by the checkpoint loaders (``cotograsp_gym.planners.pipeline.checkpoint``: the
CoToGrasp and GOAG ``<hand>.pt`` with ``weights_sha256`` in ``<hand>.json``;
``cotograsp_gym.planners.rl.planner``: ``policy.pt`` with ``policy_sha256`` in
``metadata.json``). A damaged file (bytes flipped, cut short, replaced) is refused with
:class:`DamagedFileError`, never loaded: a flipped byte in a weights file otherwise loads
silently as a different network (docs/bad_input.md).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from cotograsp_gym.errors import CoToGraspError

_CHUNK_BYTES = 1 << 20  # read 1 MiB at a time: checkpoints are a few MB


class DamagedFileError(CoToGraspError, ValueError):
    """A file on disk that is not what was written: unparsable, cut short, or not matching
    its recorded sha256. The message names the file and what makes a good one."""


def _remedy(remedy: str) -> str:
    return f"; {remedy}" if remedy else ""


def sha256_of_file(path: str | Path) -> str:
    """The sha256 hex digest (64 characters) of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for chunk in iter(lambda: handle.read(_CHUNK_BYTES), b""):
            digest.update(chunk)
    return digest.hexdigest()


def verify_sha256(path: str | Path, expected: Any, recorded_in: str | Path, remedy: str = "") -> None:
    """Check that ``path``'s sha256 is ``expected`` (as recorded in ``recorded_in``).

    Raises:
        DamagedFileError: no digest recorded (``expected`` is not a 64-hex string), or a
            different one; naming both files and ``remedy`` (e.g. "retrain with: ...").
    """
    path = Path(path)
    if not (isinstance(expected, str) and len(expected) == 64 and all(c in "0123456789abcdef" for c in expected)):
        raise DamagedFileError(
            f"{recorded_in} records no sha256 of {path.name} (got {expected!r}), so {path} cannot be "
            f"checked before loading{_remedy(remedy)}"
        )
    found = sha256_of_file(path)
    if found != expected:
        raise DamagedFileError(
            f"{path} is damaged or was replaced: its sha256 {found[:16]}... differs from the "
            f"{expected[:16]}... recorded in {recorded_in}{_remedy(remedy)}"
        )


def read_json_file(path: str | Path, remedy: str = "") -> Any:
    """The JSON value in ``path``.

    Raises:
        DamagedFileError: not UTF-8 or not JSON (cut short, overwritten), naming the file,
            the line and column, and ``remedy``.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as error:
        raise DamagedFileError(f"{path} is not UTF-8 text (byte {error.start}){_remedy(remedy)}") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as error:
        cut = " (the file ends there: cut short?)" if error.pos >= len(text.rstrip()) else ""
        raise DamagedFileError(
            f"{path} is not valid JSON: {error.msg} at line {error.lineno} column {error.colno}{cut}{_remedy(remedy)}"
        ) from None


def read_json_object(path: str | Path, remedy: str = "", required: tuple[str, ...] = ()) -> dict[str, Any]:
    """:func:`read_json_file` that must give a JSON object holding every key of ``required``."""
    value = read_json_file(path, remedy)
    if not isinstance(value, dict):
        raise DamagedFileError(f"{path} must hold a JSON object, got {type(value).__name__}{_remedy(remedy)}")
    missing = [key for key in required if key not in value]
    if missing:
        raise DamagedFileError(f"{path} lacks {missing}{_remedy(remedy)}")
    return value


def load_torch_weights(path: str | Path, remedy: str = "") -> Any:
    """``torch.load(path, weights_only=True)`` on the CPU (loading never runs code).

    Raises:
        DamagedFileError: the file cannot be read as weights (cut short, not a torch file),
            naming it and ``remedy`` instead of torch's bare ``OSError`` / ``RuntimeError``.
    """
    import torch

    path = Path(path)
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # noqa: BLE001 - torch raises OSError, RuntimeError, EOFError, UnpicklingError
        raise DamagedFileError(
            f"{path} cannot be read as a weights file ({type(error).__name__}: {str(error)[:120]}){_remedy(remedy)}"
        ) from None
