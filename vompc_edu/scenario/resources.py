"""TOML files and the files packaged with vompc-edu, shared by scenarios and studies.

Reading: `read_toml_file` and `parse_toml_text` turn every way a file can be unreadable (missing,
a directory, too large, not UTF-8, not TOML, nested too deeply) into one `InputError` line
naming the source. Packaged files: `Packaged` lists, finds and opens the ``.toml`` files of one
package directory (``vompc_edu/scenarios``, ``vompc_edu/studies``). Writing: `toml_dumps`
renders nested tables with `tomli_w`, arrays kept on one line for readability.
"""

from __future__ import annotations

import os
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import tomli_w

from vompc_edu.checks import BOUNDS, InputError, closest, one_line

__all__ = [
    "MAX_FILE_BYTES",
    "Packaged",
    "is_path",
    "parse_toml_text",
    "read_toml_file",
    "toml_dumps",
]

MAX_FILE_BYTES = int(BOUNDS["file_bytes"].high)
"""Largest accepted scenario or study file [bytes]."""

_TOML_WHERE = re.compile(r"\s*\((at line \d+, column \d+|at end of document)\)\s*$")
_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


def _toml_message(exc: Exception) -> str:
    message = one_line(exc)
    match = _TOML_WHERE.search(message)
    if match:
        what = message[: match.start()]
        what = what[:1].lower() + what[1:]
        return f"invalid TOML {match.group(1)}: {what}"
    return f"invalid TOML: {message}"


def parse_toml_text(text: str | bytes, source: str = "<upload>") -> dict:
    """The table of TOML text (str, or bytes that must be UTF-8) within `MAX_FILE_BYTES`.

    Raises
    ------
    InputError
        With `source` and no field, one readable line, for text that is not UTF-8, too
        large, not TOML, nested too deeply or holds a number beyond Python's digit limit.
    """

    def fail(reason: str) -> InputError:
        return InputError(None, reason, source)

    if isinstance(text, (bytes, bytearray, memoryview)):
        raw = bytes(text)
        if len(raw) > MAX_FILE_BYTES:
            raise fail(f"file too large ({len(raw)} bytes, at most {MAX_FILE_BYTES})")
        try:
            text = raw.decode("utf-8-sig")
        except UnicodeDecodeError as exc:
            raise fail(
                f"not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start})"
            ) from None
    elif isinstance(text, str):
        if len(text) > MAX_FILE_BYTES:
            raise fail(f"text too large ({len(text)} characters, at most {MAX_FILE_BYTES})")
    else:
        raise fail(f"expected TOML text (str or bytes), got {type(text).__name__}")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise fail(_toml_message(exc)) from None
    except RecursionError:
        raise fail("invalid TOML: nested too deeply") from None
    except ValueError as exc:  # e.g. an integer literal beyond Python's digit limit
        raise fail(f"invalid TOML: {one_line(exc) or type(exc).__name__}") from None


def read_toml_file(path: Path, source: str, kind: str = "scenario file") -> bytes:
    """The bytes of a TOML file of at most `MAX_FILE_BYTES`, for `parse_toml_text`.

    A missing, unreadable or too large file raises `InputError` with `source` and one
    readable line (`kind` names what a directory is not).
    """

    def fail(reason: str) -> InputError:
        return InputError(None, reason, source)

    try:
        with Path(path).open("rb") as handle:
            raw = handle.read(MAX_FILE_BYTES + 1)
    except FileNotFoundError:
        raise fail("no such file") from None
    except IsADirectoryError:
        raise fail(f"is a directory, not a {kind}") from None
    except PermissionError:
        raise fail("permission denied") from None
    except OSError as exc:
        raise fail(f"cannot read ({exc.strerror or exc})") from None
    if len(raw) > MAX_FILE_BYTES:
        raise fail(f"file too large (more than {MAX_FILE_BYTES} bytes)")
    return raw


def is_path(name_or_path: str | os.PathLike[str]) -> bool:
    """Whether a name given for a packaged file is a path instead.

    It is when it is a ``PathLike``, or a string ending in ``.toml`` or holding a path separator.
    """
    if isinstance(name_or_path, os.PathLike):
        return True
    return name_or_path.endswith(".toml") or "/" in name_or_path or os.sep in name_or_path


@dataclass(frozen=True)
class Packaged:
    """The ``.toml`` files of one directory of the package, by stem.

    Parameters
    ----------
    directory
        Directory inside ``vompc_edu`` (``"scenarios"``, ``"studies"``).
    what
        What one file holds, for messages (``"scenario"``, ``"study"``).
    table
        The table whose ``description`` key describes a file (``"scenario"``, ``"study"``).
    """

    directory: str
    what: str
    table: str

    def _root(self) -> Any:
        return resources.files("vompc_edu").joinpath(self.directory)

    def names(self) -> list[str]:
        """Stems of the packaged files, sorted."""
        return sorted(
            entry.name[: -len(".toml")]
            for entry in self._root().iterdir()
            if entry.name.endswith(".toml") and entry.is_file()
        )

    def path(self, name: str) -> Path:
        """Path of the packaged file `name`; `InputError` listing the packaged ones otherwise."""
        names = self.names()
        if not isinstance(name, str) or name not in names:
            hint = closest(name, names) if isinstance(name, str) else None
            more = f"; did you mean {hint!r}?" if hint else ""
            raise InputError(
                None, f"unknown {self.what} {name!r} (packaged: {', '.join(names)}){more}"
            )
        return Path(str(self._root().joinpath(f"{name}.toml")))

    def read_bytes(self, name: str) -> bytes:
        """The content of the packaged file `name` (checked by `path`)."""
        self.path(name)
        return self._root().joinpath(f"{name}.toml").read_bytes()

    def listing(self) -> list[tuple[str, str]]:
        """``(name, description)`` of every packaged file, sorted by name."""
        out = []
        for name in self.names():
            try:
                data = tomllib.loads(self._root().joinpath(f"{name}.toml").read_text("utf-8"))
                description = str(data.get(self.table, {}).get("description", ""))
            except (OSError, ValueError, AttributeError):
                description = ""
            out.append((name, description))
        return out


# ---------------------------------------------------------------------------------------------
# writing: tomli_w renders every scalar; arrays are kept on one line for readability


def _toml_scalar(value: Any) -> str:
    text = tomli_w.dumps({"v": value})
    return text[len("v = ") :].rstrip("\n")


def _toml_key(key: str) -> str:
    return key if _BARE_KEY.fullmatch(key) else _toml_scalar(key)


def _is_table_array(value: Any) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(v, Mapping) for v in value)


def _toml_inline(value: Any) -> str:
    if isinstance(value, Mapping):
        items = ", ".join(f"{_toml_key(k)} = {_toml_inline(v)}" for k, v in value.items())
        return "{ " + items + " }" if items else "{}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_inline(v) for v in value) + "]"
    return _toml_scalar(value)


def toml_dumps(data: Mapping[str, Any]) -> str:
    """TOML text of nested tables: plain keys first, then sub-tables and arrays of tables."""
    lines: list[str] = []

    def table(path: list[str], content: Mapping[str, Any], header: str | None) -> None:
        if header is not None:
            if lines:
                lines.append("")
            lines.append(header)
        for key, value in content.items():
            if not isinstance(value, Mapping) and not _is_table_array(value):
                lines.append(f"{_toml_key(key)} = {_toml_inline(value)}")
        for key, value in content.items():
            dotted = ".".join(_toml_key(k) for k in [*path, key])
            if isinstance(value, Mapping):
                table([*path, key], value, f"[{dotted}]")
            elif _is_table_array(value):
                for item in value:
                    table([*path, key], item, f"[[{dotted}]]")

    table([], data, None)
    return "\n".join(lines) + "\n"
