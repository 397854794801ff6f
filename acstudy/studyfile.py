"""Reading a study file: UTF-8 TOML of bounded size and nesting."""

from __future__ import annotations

import tomllib
from pathlib import Path
from types import MappingProxyType
from typing import Any

from acstudy.errors import StudyError

#: largest study file read, bytes, and deepest nesting of tables and arrays accepted
MAX_STUDY_BYTES = 8 * 2**20
MAX_DEPTH = 32


def parse_toml(path: Path | str) -> dict[str, Any]:
    """The parsed study file; StudyError when it cannot be read or is not TOML."""
    path = Path(path)

    def refuse(message: str) -> StudyError:
        return StudyError(path, [("", message)])
    try:
        if path.is_dir():
            raise refuse("is a directory, not a study file")
        if not path.exists():
            raise refuse("file not found")
        if not path.is_file():
            raise refuse("is not a regular file")
        with open(path, "rb") as handle:
            raw = handle.read(MAX_STUDY_BYTES + 1)
    except (OSError, ValueError) as exc:  # ValueError: a NUL byte in the path
        raise refuse(f"cannot be read: {getattr(exc, 'strerror', None) or exc}") from None
    if len(raw) > MAX_STUDY_BYTES:
        raise refuse(f"larger than {MAX_STUDY_BYTES // 2**20} MiB: not a study file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise refuse(f"not UTF-8 text (byte {raw[exc.start]:#04x} at offset {exc.start})") \
            from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise refuse(f"TOML syntax error: {exc}") from None
    except RecursionError:
        raise refuse(f"tables or arrays nested more than {MAX_DEPTH} deep") from None
    except ValueError as exc:  # e.g. an integer with more digits than Python converts
        raise refuse(f"TOML value error: {exc}") from None
    return data


def too_deep(data: Any) -> bool:
    """Whether tables or arrays nest more than ``MAX_DEPTH`` deep in ``data``."""
    stack = [(data, 0)]
    while stack:
        value, depth = stack.pop()
        if depth > MAX_DEPTH:
            return True
        if isinstance(value, dict):
            stack.extend((v, depth + 1) for v in value.values())
        elif isinstance(value, list):
            stack.extend((v, depth + 1) for v in value)
    return False


#: the study file schema this code writes and reads; older ones it still reads (one release,
#: with a FutureWarning) map to what changed since, and the replacement
SCHEMA = 2
SCHEMA_CHANGES = MappingProxyType({
    1: "schema 2 declares measurement noise and bias on sensed outputs only: on the A/C plants "
       "SH is computed from pe and T_eo, so give noise on pe and T_eo instead of SH; then write "
       "schema = 2",
})


def schema_change(version: int) -> str | None:
    """What changed since study file schema ``version`` (None for the current one)."""
    return SCHEMA_CHANGES.get(version)
