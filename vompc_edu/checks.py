"""One checker for every input: files, the command line, viewer fields and the public API.

Every check raises `InputError`, which carries three parts and prints them in one grammar::

    {source}: {field}: {reason}    paper.toml: robots[1].radius: must be positive, got -0.2

`source` says where the input came from (a file name, ``"<upload>"``, ``"--dt"``, or nothing for
a Python call), `field` is the path of the offending entry, and `reason` says what is wrong with
the offending value. A reader that checks a nested record re-roots the error instead of
rewriting its text: ``with within("robots[1]"): RobotSpec(...)`` turns the field ``radius`` into
``robots[1].radius``.

The numeric limits of every quantity live in one table, `BOUNDS`: they keep the arithmetic of
the controller (squares of distances, products of speeds and times) far from float overflow,
and they are the same whether a value comes from a file, a viewer field or a Python call.
"""

from __future__ import annotations

import contextlib
import datetime
import difflib
import math
import re
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "BOUNDS",
    "Bound",
    "InputError",
    "array",
    "choice",
    "closest",
    "command_line_type",
    "describe",
    "field_path",
    "flag",
    "integer",
    "keys",
    "listing",
    "number",
    "one_line",
    "strings",
    "table",
    "tables",
    "text",
    "vector",
    "within",
]


class InputError(ValueError):
    """Bad input: ``"{source}: {field}: {reason}"``, the parts that are known.

    Parameters
    ----------
    field
        Path of the offending entry (``robots[1].radius``, ``mpc.weights.slack``), or ``None``
        when the problem concerns the whole input (invalid TOML, a missing file).
    reason
        What is wrong, in a few words, with the offending value where there is one.
    source
        Where the input came from (a file name, ``"<upload>"``, a command-line option), or
        ``None`` for a Python call.
    """

    def __init__(self, field: str | None, reason: str, source: str | None = None) -> None:
        self.source = one_line(source) if source else None
        self.field = one_line(field) if field else None
        self.reason = one_line(reason)
        super().__init__(": ".join(p for p in (self.source, self.field, self.reason) if p))

    def within(self, prefix: str | None) -> InputError:
        """The same error, its field re-rooted under `prefix` (``radius``: ``robots[1].radius``)."""
        if not prefix:
            return self
        field = prefix if not self.field else _join(prefix, self.field)
        return type(self)(field, self.reason, self.source)

    def from_source(self, source: str | None) -> InputError:
        """The same error, said to come from `source` (kept when it already names one)."""
        if self.source or not source:
            return self
        return type(self)(self.field, self.reason, source)

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (self.field, self.reason, self.source))


def _join(prefix: str, field: str) -> str:
    return prefix + field if field.startswith("[") else f"{prefix}.{field}"


@contextlib.contextmanager
def within(prefix: str | None, source: str | None = None) -> Iterator[None]:
    """Re-root every `InputError` raised inside under `prefix`, and give it `source`."""
    try:
        yield
    except InputError as exc:
        raise exc.within(prefix).from_source(source) from None


# ---------------------------------------------------------------------------------------------
# the table of bounds


@dataclass(frozen=True)
class Bound:
    """The accepted range of one kind of quantity: `low` <= value <= `high`, in `unit`."""

    low: float
    high: float
    unit: str = ""

    def describe(self) -> str:
        """The range in words, for a message: ``within ±1e+06 m``, ``at least 1``."""
        unit = f" {self.unit}" if self.unit else ""
        if self.low == -self.high:
            return f"within ±{self.high:g}{unit}"
        if self.high == math.inf:
            return f"at least {self.low:g}{unit}"
        return f"between {self.low:g} and {self.high:g}{unit}"


MAX_MAGNITUDE = 1e12
"""Largest magnitude the controller's arithmetic accepts: its squares stay far below 1e308."""
MIN_SCALE = 1e-12
"""Smallest positive length [m] or time [s]: a division by it stays finite."""

BOUNDS: Mapping[str, Bound] = {
    # geometry and motion
    "coordinate": Bound(-1e6, 1e6, "m"),
    "length": Bound(MIN_SCALE, 1e6, "m"),
    "distance": Bound(0.0, 1e6, "m"),
    "speed": Bound(0.0, 1e3, "m/s"),
    "velocity": Bound(-1e3, 1e3, "m/s"),
    "angle": Bound(-1e6, 1e6, "rad"),
    "time": Bound(-1e5, 1e5, "s"),
    "duration": Bound(MIN_SCALE, 1e5, "s"),
    "interval": Bound(0.0, 1e5, "s"),
    "magnitude": Bound(-MAX_MAGNITUDE, MAX_MAGNITUDE),
    "scale": Bound(MIN_SCALE, MAX_MAGNITUDE),
    # the controller
    "weight": Bound(0.0, 1e12),
    "horizon": Bound(1, 1000, "steps"),
    "iterations": Bound(1, 1000),
    "slots": Bound(0, 10_000, "rows"),
    "responsibility": Bound(MIN_SCALE, 1.0),
    "tolerance": Bound(0.0, 1e6),
    # counts in files and studies
    "robots": Bound(1, 1000),
    "obstacles": Bound(0, 10_000),
    "waypoints": Bound(2, 10_000),
    "seeds": Bound(1, 1_000_000),
    "seed": Bound(0, 2**63 - 1),
    "runs": Bound(1, 1_000_000),
    "file_bytes": Bound(0, 1_000_000, "bytes"),
    "port": Bound(0, 65535),
    # random encounters of a study
    "encounter_obstacles": Bound(0, 100),
    "speed_fraction": Bound(0.0, 5.0, "of the top speed"),
    "obstacle_radius": Bound(1e-3, 1e3, "m"),
    "path_length": Bound(1e-3, 1e6, "m"),
    "heading_deg": Bound(-720.0, 720.0, "deg"),
    "lateral_offset": Bound(-1e3, 1e3, "m"),
    "clearance": Bound(0.0, 1e3, "m"),
}
"""Every bound of the package, by the kind of quantity it limits."""

SMALL_ARRAY = 16
"""Arrays up to this many entries are checked on Python floats (`array`)."""
MAX_NAME_LENGTH = 100
"""Longest accepted name (scenario, robot, variant) [characters]."""
MAX_TEXT_LENGTH = 500
"""Longest accepted free text (a description) [characters]."""


def _bound(bound: str | Bound | None) -> Bound | None:
    if bound is None or isinstance(bound, Bound):
        return bound
    return BOUNDS[bound]


# ---------------------------------------------------------------------------------------------
# messages


def one_line(text: Any) -> str:
    """`text` on one line, runs of white space collapsed."""
    return " ".join(str(text).split())


def describe(value: Any) -> str:
    """Render a given value for a message, in TOML spelling, short and on one line."""
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        if abs(int(value)) < 10**15:
            return str(int(value))
        try:
            return f"{float(value):.3g}"
        except OverflowError:
            return "an integer too large to represent"
    if isinstance(value, (float, np.floating)):
        value = float(value)
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        shown = value if len(value) <= 40 else value[:37] + "..."
        return f"string {shown!r}"
    if isinstance(value, np.ndarray):
        return f"an array of shape {value.shape}"
    if isinstance(value, (list, tuple)):
        return f"an array of {len(value)} item{'s' if len(value) != 1 else ''}"
    if isinstance(value, Mapping):
        return "a table"
    if isinstance(value, (datetime.date, datetime.time)):
        return f"a date/time {value.isoformat()}"
    if value is None:
        return "nothing"
    return f"a {type(value).__name__}"


_NAME_RE = re.compile(r"[A-Za-z0-9_-]+")


def field_path(path: str | None, key: str) -> str:
    """`path.key` for an error message, the key quoted when it is not a plain name.

    An empty, blank or control-character key is then still visible in the message.
    """
    name = key if _NAME_RE.fullmatch(key) else repr(key)
    return f"{path}.{name}" if path else name


def closest(word: str, options: Iterable[str]) -> str | None:
    """The option most like `word` (a likely typo), or ``None``."""
    found = difflib.get_close_matches(word, list(options), n=1, cutoff=0.6)
    return found[0] if found else None


def listing(names: Iterable[str], limit: int = 12) -> str:
    """`names` joined by commas, cut after `limit` with the count of all of them."""
    names = list(names)
    shown = ", ".join(names[:limit])
    return shown + f", ... ({len(names)} in all)" if len(names) > limit else shown


# ---------------------------------------------------------------------------------------------
# the checks


def number(
    value: Any,
    field: str | None,
    bound: str | Bound | None = None,
    *,
    positive: bool = False,
    nonnegative: bool = False,
    source: str | None = None,
) -> float:
    """`value` as a finite float within `bound` (a `BOUNDS` key or a `Bound`).

    `positive` and `nonnegative` add a sign condition reported in those words, which read
    better than a range when the range's other end is far away.
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.number)):
        raise InputError(field, f"must be a number, got {describe(value)}", source)
    try:
        result = float(value)
    except OverflowError:
        raise InputError(field, f"must be finite, got {describe(value)}", source) from None
    if not math.isfinite(result):
        raise InputError(field, f"must be finite, got {describe(result)}", source)
    if positive and result <= 0:
        raise InputError(field, f"must be positive, got {result!r}", source)
    if nonnegative and result < 0:
        raise InputError(field, f"must be non-negative, got {result!r}", source)
    limits = _bound(bound)
    if limits is not None and not limits.low <= result <= limits.high:
        raise InputError(field, f"must be {limits.describe()}, got {result!r}", source)
    return result


def integer(
    value: Any,
    field: str | None,
    bound: str | Bound | None = None,
    *,
    minimum: int | None = None,
    source: str | None = None,
) -> int:
    """`value` as an int (not a bool, not a float) within `bound` and at least `minimum`."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise InputError(field, f"must be an integer, got {describe(value)}", source)
    result = int(value)
    if minimum is not None and result < minimum:
        raise InputError(field, f"must be at least {minimum}, got {result}", source)
    limits = _bound(bound)
    if limits is not None and not limits.low <= result <= limits.high:
        raise InputError(field, f"must be {limits.describe()}, got {result}", source)
    return result


def flag(value: Any, field: str | None, *, source: str | None = None) -> bool:
    """`value` as a bool: only ``True`` or ``False`` (no 0/1, no strings)."""
    if not isinstance(value, (bool, np.bool_)):
        raise InputError(field, f"must be true or false, got {describe(value)}", source)
    return bool(value)


def text(
    value: Any,
    field: str | None,
    *,
    allow_empty: bool = False,
    max_length: int | None = None,
    printable: bool = False,
    source: str | None = None,
) -> str:
    """`value` as a string, non-empty unless `allow_empty`, at most `max_length` long."""
    if not isinstance(value, str):
        raise InputError(field, f"must be a string, got {describe(value)}", source)
    if not value and not allow_empty:
        raise InputError(field, "must not be empty", source)
    if max_length is not None and len(value) > max_length:
        raise InputError(
            field, f"must be at most {max_length} characters, got {len(value)}", source
        )
    if printable and not value.isprintable():
        raise InputError(field, f"must hold printable characters only, got {value!r}", source)
    return value


def choice(
    value: Any, field: str | None, options: Sequence[str], *, source: str | None = None
) -> str:
    """`value` if it is one of `options`; otherwise the error lists them and names a likely typo."""
    if isinstance(value, str) and value in options:
        return value
    given = describe(value)
    hint = closest(value, options) if isinstance(value, str) else None
    reason = f"must be one of {listing(options)}, got {given}"
    if hint:
        reason += f" (did you mean {hint!r}?)"
    raise InputError(field, reason, source)


def vector(
    value: Any,
    field: str | None,
    bound: str | Bound | None = None,
    *,
    size: int = 2,
    source: str | None = None,
) -> np.ndarray:
    """`value` as a read-only float array of `size` numbers, each checked by `number`."""
    if isinstance(value, np.ndarray):
        value = value.tolist() if value.ndim == 1 else value
    if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)):
        raise InputError(
            field, f"must be an array of {size} numbers, got {describe(value)}", source
        )
    if len(value) != size:
        raise InputError(
            field, f"must be an array of {size} numbers, got {len(value)} items", source
        )
    parts = [number(v, f"{field or ''}[{k}]", bound, source=source) for k, v in enumerate(value)]
    result = np.array(parts, dtype=float)
    result.setflags(write=False)
    return result


def array(
    value: Any,
    field: str | None,
    shape: tuple[int | None, ...],
    bound: str | Bound | None = "magnitude",
    *,
    source: str | None = None,
) -> np.ndarray:
    """`value` as a finite float array of `shape` (``None``: any length), within `bound`.

    The default bound is the range the controller's rows are built for without further
    checks (`BOUNDS["magnitude"]`).
    """
    if isinstance(value, (str, bytes)):
        raise InputError(field, f"must be an array of numbers, got {describe(value)}", source)
    try:
        result = np.array(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise InputError(
            field, f"must be an array of numbers, got {describe(value)}", source
        ) from None
    if result.shape != shape and (
        result.ndim != len(shape)
        or any(s is not None and s != a for s, a in zip(shape, result.shape, strict=True))
    ):
        want = (
            "("
            + ", ".join("n" if s is None else str(s) for s in shape)
            + ("," if len(shape) == 1 else "")
            + ")"
        )
        raise InputError(field, f"must have shape {want}, got {result.shape}", source)
    if not result.size:
        return result
    if result.size <= SMALL_ARRAY:
        # a state or a point: Python floats cost less than numpy's reductions
        values = result.ravel().tolist()
        if not all(map(math.isfinite, values)):
            raise InputError(field, "must be finite", source)
        low, high = min(values), max(values)
    else:
        # NaN propagates through min and max, and an infinity is one of them: two
        # reductions decide both the finiteness and the range
        low, high = float(result.min()), float(result.max())
        if not (math.isfinite(low) and math.isfinite(high)):
            raise InputError(field, "must be finite", source)
    limits = _bound(bound)
    if limits is not None and (low < limits.low or high > limits.high):
        raise InputError(field, f"must be {limits.describe()} element-wise", source)
    return result


# ---------------------------------------------------------------------------------------------
# tables (parsed TOML)


def table(value: Any, field: str | None, *, source: str | None = None) -> dict[str, Any]:
    """`value` as a dict, when it is a table (a mapping)."""
    if not isinstance(value, Mapping):
        raise InputError(field, f"must be a table, got {describe(value)}", source)
    return dict(value)


def keys(
    mapping: Mapping[str, Any],
    field: str | None,
    allowed: Sequence[str],
    required: Sequence[str] = (),
    *,
    source: str | None = None,
) -> None:
    """Check that every key of `mapping` is one of `allowed` and each of `required` is present.

    An unknown key's error names its likely intent (a typo); the error's field is the key's
    path under `field`.
    """
    for key in mapping:
        if key not in allowed:
            hint = closest(str(key), allowed)
            reason = (
                f"unknown key, did you mean {hint!r}?"
                if hint
                else (f"unknown key (allowed: {', '.join(allowed)})")
            )
            raise InputError(field_path(field, str(key)), reason, source)
    for key in required:
        if key not in mapping:
            raise InputError(field_path(field, key), "missing required key", source)


def tables(
    value: Any,
    field: str,
    bound: str | Bound | None = None,
    *,
    source: str | None = None,
) -> list[dict[str, Any]]:
    """`value` as a list of tables (a TOML ``[[field]]`` array), its length within `bound`."""
    if not isinstance(value, (list, tuple)):
        raise InputError(
            field, f"must be an array of tables ([[{field}]]), got {describe(value)}", source
        )
    limits = _bound(bound)
    if limits is not None and len(value) > limits.high:
        raise InputError(
            field, f"must hold at most {limits.high:g} entries, got {len(value)}", source
        )
    return [table(item, f"{field}[{k}]", source=source) for k, item in enumerate(value)]


def strings(value: Any, field: str | None, *, source: str | None = None) -> tuple[str, ...]:
    """`value` as a tuple of non-empty strings (a TOML array of strings)."""
    if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)):
        raise InputError(field, f"must be an array of strings, got {describe(value)}", source)
    return tuple(text(v, f"{field or ''}[{k}]", source=source) for k, v in enumerate(value))


def command_line_type(
    convert: Callable[[str], Any], check: Callable[[Any], Any], what: str
) -> Callable[[str], Any]:
    """An argparse ``type=``: `convert` the text, then `check` the value with this module.

    A failure is an ``argparse.ArgumentTypeError`` carrying only the reason; argparse puts
    the option's name in front, so the command prints one line such as
    ``argument --port: must be between 0 and 65535, got 70000``. `what` names the expected
    kind when the conversion itself fails (``not an integer: 'x'``).
    """
    import argparse

    def parse(text: str) -> Any:
        try:
            value = convert(text)
        except (ValueError, OverflowError):
            raise argparse.ArgumentTypeError(f"not {what}: {text!r}") from None
        try:
            return check(value)
        except InputError as exc:
            raise argparse.ArgumentTypeError(exc.reason) from None

    parse.__name__ = what  # argparse shows it for a conversion it cannot name otherwise
    return parse
