"""The one input checker: its grammar, re-rooting, bounds and every kind of check."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

from vompc_edu import checks
from vompc_edu.checks import BOUNDS, Bound, InputError, within


def test_message_grammar_names_source_field_and_reason() -> None:
    err = InputError("robots[1].radius", "must be positive, got -0.2", "paper.toml")
    assert str(err) == "paper.toml: robots[1].radius: must be positive, got -0.2"
    assert str(InputError(None, "invalid TOML", "x.toml")) == "x.toml: invalid TOML"
    assert str(InputError("dt", "must be positive")) == "dt: must be positive"
    assert isinstance(err, ValueError)


def test_within_reroots_nested_fields_and_keeps_reason() -> None:
    def nested() -> None:
        with within("robots[1]", source="a.toml"), within("offset"):
            checks.vector([0.0, math.nan], "value")

    with pytest.raises(InputError) as info:
        nested()
    err = info.value
    assert err.field == "robots[1].offset.value[1]"
    assert err.source == "a.toml"
    assert err.reason == "must be finite, got nan"
    assert InputError("[2]", "x").within("obstacles").field == "obstacles[2]"


def test_error_survives_pickling_between_processes() -> None:
    err = InputError("mpc.dt", "must be positive", "s.toml")
    again = pickle.loads(pickle.dumps(err))
    assert (again.field, again.reason, again.source) == (err.field, err.reason, err.source)
    assert str(again) == str(err)


@pytest.mark.parametrize(
    ("value", "reason"),
    [
        (True, "must be a number, got true"),
        ("1", "must be a number, got string '1'"),
        (math.inf, "must be finite, got inf"),
        (10**400, "must be finite"),
        (-1.0, "must be positive, got -1.0"),
    ],
)
def test_number_rejects_with_reason(value, reason) -> None:
    with pytest.raises(InputError, match="radius") as info:
        checks.number(value, "radius", "length", positive=True)
    assert info.value.reason.startswith(reason)


def test_number_bounds_come_from_the_one_table() -> None:
    high = BOUNDS["coordinate"].high
    assert checks.number(high, "x", "coordinate") == high
    with pytest.raises(InputError, match=r"within ±1e\+06 m"):
        checks.number(np.nextafter(high, math.inf), "x", "coordinate")
    assert checks.number(np.float32(2.5), "x", Bound(0, 3)) == 2.5


def test_integer_flag_text_and_choice() -> None:
    assert checks.integer(np.int64(3), "n", minimum=1) == 3
    for bad in (1.0, True, "3"):
        with pytest.raises(InputError, match="must be an integer"):
            checks.integer(bad, "n")
    with pytest.raises(InputError, match="at least 1, got 0"):
        checks.integer(0, "n", minimum=1)
    with pytest.raises(InputError, match="true or false, got 1"):
        checks.flag(1, "on")
    with pytest.raises(InputError, match="must not be empty"):
        checks.text("", "name")
    with pytest.raises(InputError, match="printable"):
        checks.text("a\x00", "name", printable=True)
    assert checks.choice("osqp", "solver", ["osqp", "piqp"]) == "osqp"
    with pytest.raises(InputError, match=r"one of osqp, piqp.*did you mean 'piqp'"):
        checks.choice("piq", "solver", ["osqp", "piqp"])


def test_vector_and_array_shapes() -> None:
    v = checks.vector(np.array([1, 2]), "p")
    assert v.tolist() == [1.0, 2.0]
    assert not v.flags.writeable
    with pytest.raises(InputError, match="array of 2 numbers, got 3 items"):
        checks.vector([1, 2, 3], "p")
    a = checks.array([[1, 2], [3, 4]], "X", (None, 2))
    assert a.shape == (2, 2)
    with pytest.raises(InputError, match=r"shape \(n, 3\)"):
        checks.array([[1, 2]], "X", (None, 3))
    with pytest.raises(InputError, match="element-wise"):
        checks.array([2 * checks.MAX_MAGNITUDE], "X", (1,))


@pytest.mark.parametrize("shape", [(7,), (3, 4), (2, 3, 2), (5, 6), (40,)])
def test_array_accepts_and_refuses_as_numpy_reductions_say(shape) -> None:
    """The check against numpy's isfinite and bounds, on F-ordered input too.

    Small arrays (`SMALL_ARRAY`) are checked on Python floats, larger ones by min and max.
    """
    assert 7 <= checks.SMALL_ARRAY < 30  # the shapes exercise both paths
    rng = np.random.default_rng(len(shape))
    bound = BOUNDS["velocity"]
    for trial in range(200):
        value = rng.uniform(-1.2e3, 1.2e3, size=shape)
        if trial % 3 == 0:
            value.flat[rng.integers(value.size)] = rng.choice([math.nan, math.inf, -math.inf])
        if trial % 5 == 0:
            value = np.asfortranarray(value)
        finite = bool(np.all(np.isfinite(value)))
        inside = finite and value.min() >= bound.low and value.max() <= bound.high
        if inside:
            np.testing.assert_array_equal(checks.array(value, "v", shape, "velocity"), value)
            continue
        with pytest.raises(InputError) as info:
            checks.array(value, "v", shape, "velocity")
        want = "must be finite" if not finite else "must be within ±1000 m/s element-wise"
        assert info.value.reason == want


def test_table_keys_tables_and_strings_name_the_entry() -> None:
    assert checks.table({"a": 1}, "mpc") == {"a": 1}
    with pytest.raises(InputError, match="must be a table, got 3") as info:
        checks.table(3, "mpc.weights")
    assert info.value.field == "mpc.weights"
    with pytest.raises(InputError, match="did you mean 'horizon'") as info:
        checks.keys({"horizn": 1}, "mpc", ("horizon", "dt"))
    assert info.value.field == "mpc.horizn"
    with pytest.raises(InputError, match="missing required key") as info:
        checks.keys({}, "robots[0]", ("name",), ("name",))
    assert info.value.field == "robots[0].name"
    with pytest.raises(InputError) as info:
        checks.keys({"": 1}, "scenario", ("name",))
    assert info.value.field == "scenario.''"  # an empty key stays visible
    assert checks.tables([{"a": 1}], "robots", "robots") == [{"a": 1}]
    with pytest.raises(InputError, match=r"array of tables \(\[\[robots\]\]\)"):
        checks.tables(5, "robots")
    with pytest.raises(InputError, match="at most 1000 entries, got 1001"):
        checks.tables([{}] * 1001, "robots", "robots")
    with pytest.raises(InputError) as info:
        checks.tables([{}, 2], "obstacles")
    assert info.value.field == "obstacles[1]"
    assert checks.strings(["osqp", "piqp"], "fallback") == ("osqp", "piqp")
    with pytest.raises(InputError) as info:
        checks.strings(["osqp", 2], "fallback")
    assert (info.value.field, info.value.reason) == ("fallback[1]", "must be a string, got 2")


def test_listing_cuts_long_lists_and_counts_them() -> None:
    names = [f"r{k}" for k in range(20)]
    assert checks.listing(names[:3]) == "r0, r1, r2"
    assert checks.listing(names) == ", ".join(names[:12]) + ", ... (20 in all)"
