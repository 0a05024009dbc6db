"""Malformed scenario and study files: the loaders answer with one readable line, never a traceback.

A property-based fuzzer starts from valid bases (every packaged scenario's `to_dict()`, the
packaged studies) and mutates them structurally: keys dropped or added at any depth,
values replaced by values of other types, NaN, inf, huge, negative and zero numbers, empty
lists, arrays of the wrong length, neighbours that do not exist, duplicate names. The
result is serialised with `tomli_w` (valid TOML), or broken at the byte level (non-UTF-8
bytes, random bytes, truncated text, TOML syntax errors). The oracle is the loader's
contract:

* `scenario_from_toml` returns a valid `Scenario` (then a `Simulation` of it takes one
  step with finite inputs and states), or raises `ScenarioError` whose message is one line
  starting with the source and, whenever the text was valid TOML, naming a field;
* the same for studies (`spec_from_toml`, `SweepSpecError`);
* the CLI answers a malformed file with exit code 2 and one line on standard error.

Any other exception fails the test. Each test prints how many examples it ran and how
they ended; the `slow` variants run more examples.
"""

from __future__ import annotations

import copy
import datetime
import math
import tomllib
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vompc_edu.backends import UnknownSolverError, available_solvers
from vompc_edu.cli import main
from vompc_edu.scenario import (
    ScenarioError,
    list_scenarios,
    load_scenario,
    packaged_scenario_path,
    scenario_from_toml,
)
from vompc_edu.sim import Simulation
from vompc_edu.sweep import SweepSpecError, packaged_study_path, spec_from_toml

PACKAGED = [name for name, _ in list_scenarios()]
SCENARIO_BASES = {name: load_scenario(name).to_dict() for name in PACKAGED}


def _study_bases() -> dict[str, dict]:
    """The packaged studies (seeds cut to 3, so a valid variant's tasks are cheap to list),
    and one with its scenario written inline."""
    bases = {}
    for name in ("encounters", "paper_settings"):
        data = tomllib.loads(packaged_study_path(name).read_text("utf-8"))
        if data["study"].get("seeds", 1) > 1:
            data["study"]["seeds"] = 3
        bases[name] = data
    inline = {
        "study": {"name": "inline", "seeds": 2},
        "grid": {"controller": ["vompc", "orca"], "horizon": [5, 10]},
        "encounters": {"count": 1, "speed": [0.2, 0.5], "arrival": [5.0, 8.0]},
        **SCENARIO_BASES["head_on"],
    }
    inline["scenario"] = dict(inline["scenario"], duration=12.0)
    bases["inline"] = inline
    return bases


STUDY_BASES = _study_bases()

FUZZ = {"deadline": None, "suppress_health_check": [HealthCheck.too_slow]}
EXAMPLES = {"scenario": 250, "bytes": 150, "study": 150, "cli": 12}
"""Examples per test in the default suite (the `slow` variants run ten times as many)."""


# ---------------------------------------------------------------------------------- values

SPECIAL_NUMBERS = [
    math.nan, math.inf, -math.inf, 0, 0.0, -0.0, -1, -1.0, -0.25, 1e-320, 5e-324,
    1e308, -1e308, 1e30, 10**30, 2**63, -(2**63), 10**400,
]  # fmt: skip

other_values = st.one_of(
    st.sampled_from(SPECIAL_NUMBERS),
    st.text(max_size=8),
    st.booleans(),
    st.integers(-10, 100),
    st.floats(allow_nan=True, allow_infinity=True),
    st.lists(st.floats(-10, 10), max_size=4),
    st.lists(st.text(max_size=3), max_size=3),
    st.dictionaries(st.text(max_size=4), st.integers(-3, 3), max_size=2),
    st.dates(),
    st.datetimes(),
    st.times(),
)


def nodes(data, path=()):
    """Every `(path, value)` of a nested dict/list, the root included."""
    yield path, data
    if isinstance(data, dict):
        for key, value in data.items():
            yield from nodes(value, (*path, key))
    elif isinstance(data, list):
        for k, value in enumerate(data):
            yield from nodes(value, (*path, k))


def parent_of(data, path):
    target = data
    for part in path[:-1]:
        target = target[part]
    return target


def derived_number(x, how: str):
    """A number made from `x`: its negation, zero, a huge multiple, or twice or half of it."""
    if how == "double":
        return 2 * x
    if how == "half":
        return x / 2 if isinstance(x, float) else x // 2
    if how == "negative":
        return -abs(x) if x else -1.0
    if how == "zero":
        return type(x)(0)
    return x * 10**12 if isinstance(x, int) else x * 1e300


@st.composite
def mutation(draw, data):
    """Apply one structural mutation to `data` in place; return a short description."""
    everything = list(nodes(data))
    inner = [(p, v) for p, v in everything if p]
    kind = draw(
        st.sampled_from(
            [
                "delete", "add", "replace", "derive", "wrong_length", "empty",
                "neighbour", "duplicate_name",
            ]
        )
    )  # fmt: skip
    if kind == "delete" and inner:
        path, _ = draw(st.sampled_from(inner))
        del parent_of(data, path)[path[-1]]
        return f"delete {path}"
    if kind == "add":
        containers = [(p, v) for p, v in everything if isinstance(v, (dict, list))]
        path, target = draw(st.sampled_from(containers))
        value = draw(other_values)
        if isinstance(target, dict):
            key = draw(st.text(min_size=1, max_size=8) | st.sampled_from(["radius", "speed", "x"]))
            target[key] = value
        else:
            target.append(value)
        return f"add at {path}"
    if kind == "replace" and inner:
        path, _ = draw(st.sampled_from(inner))
        parent_of(data, path)[path[-1]] = draw(other_values)
        return f"replace {path}"
    numbers = [
        (p, v)
        for p, v in inner
        if (isinstance(v, int) and not isinstance(v, bool) and abs(v) < 2**63)
        or (isinstance(v, float) and math.isfinite(v))
    ]
    if kind == "derive" and numbers:
        path, value = draw(st.sampled_from(numbers))
        how = draw(st.sampled_from(["negative", "zero", "huge", "double", "half"]))
        parent_of(data, path)[path[-1]] = derived_number(value, how)
        return f"{how} {path}"
    pairs = [
        (p, v)
        for p, v in inner
        if isinstance(v, list) and v and all(isinstance(x, (int, float)) for x in v)
    ]
    if kind == "wrong_length" and pairs:
        path, value = draw(st.sampled_from(pairs))
        n = draw(st.sampled_from([0, 1, 3, 4]))
        parent_of(data, path)[path[-1]] = (value * 4)[:n]
        return f"length {n} at {path}"
    lists = [(p, v) for p, v in inner if isinstance(v, list)]
    if kind == "empty" and lists:
        path, _ = draw(st.sampled_from(lists))
        parent_of(data, path)[path[-1]] = []
        return f"empty {path}"
    robots = data.get("robots") if isinstance(data, dict) else None
    robot_tables = [r for r in robots if isinstance(r, dict)] if isinstance(robots, list) else []
    if kind == "neighbour" and robot_tables:
        robot = draw(st.sampled_from(robot_tables))
        names = robot.get("neighbours")
        names = list(names) if isinstance(names, list) else []
        how = draw(st.sampled_from(["unknown", "self", "twice"]))
        if how == "unknown":
            names.append(draw(st.sampled_from(["ghost", "asr9", "asr", ""])))
        elif how == "self":
            names.append(robot.get("name", "asr1"))
        else:
            names += names[:1] or ["asr1", "asr1"]
        robot["neighbours"] = names
        return f"neighbour {how}"
    if kind == "duplicate_name":
        for key in ("robots", "obstacles"):
            tables = data.get(key) if isinstance(data, dict) else None
            if (
                isinstance(tables, list)
                and len(tables) > 1
                and all(isinstance(t, dict) for t in tables[:2])
            ):
                tables[1]["name"] = tables[0].get("name", "x")
                return f"duplicate name in {key}"
    # nothing applicable: fall back to replacing the root's first table by a value
    key = draw(st.sampled_from(sorted(data))) if isinstance(data, dict) and data else None
    if key is not None:
        data[key] = draw(other_values)
    return f"replace top-level {key}"


@st.composite
def mutated(draw, bases):
    """A base's dict after one to three mutations."""
    name = draw(st.sampled_from(sorted(bases)))
    data = copy.deepcopy(bases[name])
    done = [draw(mutation(data)) for _ in range(draw(st.integers(1, 3)))]
    return name, data, done


def serialise(data) -> bytes | None:
    """TOML bytes of `data`, or None when TOML cannot hold it (tomli_w refuses)."""
    try:
        return tomli_w.dumps(data).encode()
    except (TypeError, ValueError):
        return None


BROKEN_BYTES = [b"\xff", b"\xc3\x28", b"\x80", b"\xed\xa0\x80", b"\x00", b"\xfe\xff"]
SYNTAX_ERRORS = [b"[", b"]]", b"= 1", b'"', b"[[robots]\n", b"x = [1,,2]\n", b"\n[scenario]\n"]


@st.composite
def broken_text(draw, bases):
    """Valid TOML of a base, then broken at the byte level."""
    name = draw(st.sampled_from(sorted(bases)))
    raw = bytearray(tomli_w.dumps(bases[name]).encode())
    kind = draw(st.sampled_from(["truncate", "non_utf8", "random", "syntax", "bom"]))
    where = draw(st.integers(0, len(raw)))
    if kind == "truncate":
        del raw[where:]
    elif kind == "non_utf8":
        raw[where:where] = draw(st.sampled_from(BROKEN_BYTES))
    elif kind == "random":
        payload = draw(st.binary(min_size=1, max_size=16))
        raw[where : where + len(payload)] = payload
    elif kind == "syntax":
        raw[where:where] = draw(st.sampled_from(SYNTAX_ERRORS))
    else:
        raw[:0] = b"\xef\xbb\xbf"  # a UTF-8 byte-order mark: still a valid file
    return name, bytes(raw), kind


# --------------------------------------------------------------------------------- oracles


def parses(raw: bytes) -> bool:
    try:
        tomllib.loads(raw.decode("utf-8-sig"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError, ValueError, RecursionError):
        return False
    return True


def check_error(exc: ScenarioError, source: str, raw: bytes) -> None:
    """One line, the source first; a field path whenever the text was valid TOML."""
    message = str(exc)
    assert "\n" not in message
    assert "\r" not in message
    assert message.startswith(f"{source}: "), message
    assert "internal error" not in message, message
    assert "Traceback" not in message
    if parses(raw):
        assert exc.field, f"no field named: {message}"
    else:
        assert exc.field or "TOML" in message or "UTF-8" in message, message


def check_one_step(scenario, outcomes: Counter) -> None:
    """A valid scenario must simulate: one closed-loop step, finite inputs and states.

    Whether the named solver is installed is not the file's form: it is checked when a
    controller is built, with one line naming the solver (the CLI prefixes the field).
    """
    solver = scenario.mpc.solver
    if solver != "auto" and solver not in available_solvers(scenario.mpc.backend):
        with pytest.raises(UnknownSolverError) as caught:
            Simulation(scenario)
        assert repr(scenario.mpc.solver) in str(caught.value)
        assert "\n" not in str(caught.value)
        outcomes["valid, solver not installed"] += 1
        return
    sim = Simulation(scenario)
    results = sim.make_step()
    assert len(results) == len(scenario.robots)
    for res in results:
        assert np.all(np.isfinite(res.input)), res.status
        assert np.all(np.abs(res.input) <= sim.model.input_bound + 1e-9)
    assert np.all(np.isfinite(sim.states))
    assert sim.log.n_steps == 1
    outcomes["valid, one step taken"] += 1


def check_scenario_bytes(raw: bytes, outcomes: Counter) -> None:
    try:
        scenario = scenario_from_toml(raw, source="fuzz.toml")
    except ScenarioError as exc:
        check_error(exc, "fuzz.toml", raw)
        outcomes["ScenarioError"] += 1
        return
    check_one_step(scenario, outcomes)


def report(name: str, outcomes: Counter) -> None:
    total = sum(outcomes.values())
    parts = ", ".join(f"{v} {k}" for k, v in sorted(outcomes.items()))
    print(f"\n{name}: {total} examples ({parts})")


# ------------------------------------------------------------------------------- scenarios


def fuzz(n: int, strategy, check) -> Counter:
    """Run `check(raw_bytes, outcomes)` on `n` examples of `strategy` (bytes, or None for
    data TOML cannot represent); return the outcome counts."""
    outcomes: Counter = Counter()

    @settings(max_examples=n, **FUZZ)
    @given(strategy)
    def run(raw):
        if raw is None:
            outcomes["not representable in TOML"] += 1
            return
        check(raw, outcomes)

    run()
    return outcomes


def fuzz_scenario_dicts(n: int) -> Counter:
    return fuzz(n, mutated(SCENARIO_BASES).map(lambda c: serialise(c[1])), check_scenario_bytes)


def fuzz_scenario_bytes(n: int) -> Counter:
    return fuzz(n, broken_text(SCENARIO_BASES).map(lambda c: c[1]), check_scenario_bytes)


def test_mutated_scenarios_load_and_step_or_give_one_line_naming_the_field():
    outcomes = fuzz_scenario_dicts(EXAMPLES["scenario"])
    report("scenario mutations", outcomes)
    # the mutations reach both sides of the contract
    assert outcomes["ScenarioError"] > 0
    assert outcomes["valid, one step taken"] > 0


def test_broken_scenario_bytes_load_or_give_one_line():
    outcomes = fuzz_scenario_bytes(EXAMPLES["bytes"])
    report("scenario bytes", outcomes)
    assert outcomes["ScenarioError"] > 0


@pytest.mark.slow
def test_many_mutated_scenarios_load_and_step_or_give_one_line():
    outcomes = fuzz_scenario_dicts(10 * EXAMPLES["scenario"])
    outcomes += fuzz_scenario_bytes(10 * EXAMPLES["bytes"])
    report("scenario mutations and bytes (slow)", outcomes)
    assert outcomes["ScenarioError"] > 0


# --------------------------------------------------------------------------------- studies


def check_study_bytes(raw: bytes, outcomes: Counter, directory: Path | None = None) -> None:
    try:
        spec = spec_from_toml(raw, source="fuzz-study.toml", directory=directory)
    except SweepSpecError as exc:
        check_error(exc, "fuzz-study.toml", raw)
        outcomes["SweepSpecError"] += 1
        return
    assert spec.n_runs >= 1
    if spec.n_runs <= 24:
        try:
            tasks = spec.tasks()
        except SweepSpecError as exc:  # e.g. an encounter that cannot be placed
            check_error(exc, "fuzz-study.toml", raw)
            outcomes["SweepSpecError when listing runs"] += 1
            return
        assert len(tasks) == spec.n_runs
        assert len({t["hash"] for t in tasks}) == len(tasks)
        outcomes["valid, runs listed"] += 1
    else:
        outcomes["valid"] += 1


def fuzz_studies(n: int) -> Counter:
    strategy = st.one_of(
        mutated(STUDY_BASES).map(lambda c: serialise(c[1])),
        broken_text(STUDY_BASES).map(lambda c: c[1]),
    )
    return fuzz(n, strategy, check_study_bytes)


def test_mutated_studies_load_or_give_one_line_naming_the_field():
    outcomes = fuzz_studies(EXAMPLES["study"])
    report("study mutations and bytes", outcomes)
    assert outcomes["SweepSpecError"] > 0
    assert outcomes["valid, runs listed"] + outcomes["valid"] > 0


@pytest.mark.slow
def test_many_mutated_studies_load_or_give_one_line():
    outcomes = fuzz_studies(10 * EXAMPLES["study"])
    report("study mutations and bytes (slow)", outcomes)
    assert outcomes["SweepSpecError"] > 0


def test_study_text_may_be_bytes_or_str_alike():
    text = packaged_study_path("paper_settings").read_text("utf-8")
    assert spec_from_toml(text, "a.toml").n_runs == spec_from_toml(text.encode(), "a.toml").n_runs
    with pytest.raises(SweepSpecError, match=r"^a\.toml: not UTF-8"):
        spec_from_toml(b"\xff" + text.encode(), "a.toml")
    with pytest.raises(SweepSpecError, match=r"^a\.toml: expected TOML text"):
        spec_from_toml(3, "a.toml")  # type: ignore[arg-type]


# ------------------------------------------------------------------------------------- CLI

# Mutations that certainly make a file invalid, so the CLI must answer exit code 2.
INVALID_EDITS = {
    "nan radius": lambda d: d["robots"][0].__setitem__("radius", math.nan),
    "negative safety radius": lambda d: d["robots"][-1].__setitem__("safety_radius", -0.3),
    "zero period": lambda d: d["mpc"].__setitem__("dt", 0.0),
    "inf duration": lambda d: d["scenario"].__setitem__("duration", math.inf),
    "no robots": lambda d: d.__setitem__("robots", []),
    "unknown key": lambda d: d["mpc"].__setitem__("horizont", 20),
    "missing model": lambda d: d.pop("model"),
    "ghost neighbour": lambda d: d["robots"][0].__setitem__("neighbours", ["ghost"]),
    "position of three": lambda d: d["robots"][0].__setitem__("position", [1.0, 2.0, 3.0]),
    "huge horizon": lambda d: d["mpc"].__setitem__("horizon", 10**9),
    "numeric leader kind": lambda d: d["leader"].__setitem__("kind", 3),
    "date duration": lambda d: d["scenario"].__setitem__("duration", datetime.date(2024, 1, 1)),
}
INVALID_BYTES = {
    "non-UTF-8": lambda raw: raw[:10] + b"\xff\xfe" + raw[10:],
    "truncated": lambda raw: raw[: len(raw) // 3] + b"[[rob",
    "syntax": lambda raw: raw + b"\nx = = 1\n",
}


def one_cli_line(capsys, argv) -> tuple[int, str]:
    code = main(argv)
    err = capsys.readouterr().err
    return code, err


def cli_cases():
    return st.one_of(
        st.tuples(
            st.sampled_from(PACKAGED), st.sampled_from(sorted(INVALID_EDITS)), st.just("edit")
        ),
        st.tuples(
            st.sampled_from(PACKAGED), st.sampled_from(sorted(INVALID_BYTES)), st.just("bytes")
        ),
    )


def write_case(tmp_path: Path, name: str, what: str, how: str) -> Path:
    if how == "edit":
        data = copy.deepcopy(SCENARIO_BASES[name])
        INVALID_EDITS[what](data)
        raw = tomli_w.dumps(data).encode()
    else:
        raw = INVALID_BYTES[what](packaged_scenario_path(name).read_bytes())
    path = tmp_path / f"{name}-{what.replace(' ', '_')}.toml"
    path.write_bytes(raw)
    return path


def test_cli_run_answers_malformed_scenarios_with_exit_code_2_and_one_line(tmp_path, capsys):
    seen: Counter = Counter()

    @settings(max_examples=EXAMPLES["cli"], **FUZZ)
    @given(cli_cases())
    def run(case):
        path = write_case(tmp_path, *case)
        code, err = one_cli_line(capsys, ["run", str(path), "--duration", "1", "--no-progress"])
        assert code == 2, err
        lines = err.strip().splitlines()
        assert len(lines) == 1, err
        assert lines[0].startswith(f"vompc: error: {path}: "), lines[0]
        seen[case[1]] += 1

    run()
    report("CLI run on malformed scenarios", seen)


def test_cli_sweep_answers_malformed_studies_with_exit_code_2_and_one_line(tmp_path, capsys):
    seen: Counter = Counter()

    @settings(max_examples=EXAMPLES["cli"], **FUZZ)
    @given(mutated(STUDY_BASES), st.sampled_from(["edit", "non_utf8", "syntax"]))
    def run(case, how):
        _name, data, _done = case
        raw = serialise(data)
        if raw is None:
            return
        if how == "non_utf8":
            raw = raw[:5] + b"\xff" + raw[5:]
        elif how == "syntax":
            raw = raw + b"\n[study\n"
        path = tmp_path / "study.toml"
        path.write_bytes(raw)
        code, err = one_cli_line(capsys, ["sweep", str(path), "--dry-run"])
        lines = err.strip().splitlines()
        if code == 0:  # a mutation that left a valid study: the dry run counted it
            assert lines == []
            seen["valid"] += 1
            return
        assert code == 2, err
        assert len(lines) == 1, err
        assert lines[0].startswith(f"vompc: error: {path}: "), lines[0]
        seen["exit 2"] += 1

    run()
    report("CLI sweep --dry-run on mutated studies", seen)
    assert seen["exit 2"] > 0
