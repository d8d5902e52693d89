"""Fuzzing the command line (issue 17): generated scenario files and argument lists.

Whatever the input, ``mjcoop`` must end with status 0, 2 (bad input: exactly one line on
stderr) or 3 (divergence: one line), never a traceback, never a hang (a watchdog ends a
case after :data:`CASE_LIMIT_S`), and never a NaN or infinity in an output (the JSON is
parsed with NaN/Infinity refused; the text summary prints ``n/a`` for what does not
exist). Runs are kept short (``max_time_s`` at most 0.5 s unless the case is about
``max_time_s`` itself, with a value that is refused), so a valid case costs about one
second; hypothesis runs derandomized (fixed seed) with a bounded number of cases, no
example database and its cache in a temporary directory (tests/conftest.py): nothing is
written in the checkout.
"""

from __future__ import annotations

import contextlib
import io
import itertools
import json
import math
import signal

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scenario_fields import numeric_fields, set_path, to_toml

from mjcoop.cli import main

CASE_LIMIT_S = 60
FIELDS = numeric_fields()
PATHS = sorted(FIELDS)
BIG = 10**400
FUZZ = settings(max_examples=60, derandomize=True, database=None, deadline=None,
                print_blob=False,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow, HealthCheck.data_too_large])

ODD_VALUES = [0, -1, 1, 0.0, -0.0, 1e-300, 5e-324, 1e308, -1e308, 2**63, 2**63 - 1, -2**63,
              BIG, -BIG, math.nan, math.inf, -math.inf, True, "x", "", [1.0], {"a": 1}, []]
SURFACES = ["dry_asphalt", "wet_asphalt", "dry_cobblestone", "wet_cobblestone", "snow", "ice",
            "mu=0.5", "mu=0.0001", "mu=0.002", "mu=2", "mu=2.0000001", "mu=0", "mu=nan",
            "mu=inf", "mu=-1", "mu=", "lava", "", "MU=0.3", " snow "]
NUMBER_TEXTS = ["0", "-1", "1", "0.5", "20", "100", "300", "301", "1e308", "-1e308", "nan",
                "inf", "-inf", "5e-324", str(BIG), "abc", "", "0x10", "1_000", "3"]


class Hang(BaseException):
    """A case ran past :data:`CASE_LIMIT_S` (BaseException: nothing may swallow it)."""


def _watchdog(signum, frame):
    raise Hang(f"a case ran longer than {CASE_LIMIT_S} s")


def _no_constant(name):
    raise AssertionError(f"{name} in a JSON output")


def run_case(argv: list[str], cwd) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    old = signal.signal(signal.SIGALRM, _watchdog)
    signal.alarm(CASE_LIMIT_S)
    try:
        with contextlib.chdir(cwd), contextlib.redirect_stdout(out), \
                contextlib.redirect_stderr(err):
            try:
                code = main(argv)
            except SystemExit as exc:  # argparse's usage errors
                code = exc.code
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    return code, out.getvalue(), err.getvalue()


def check_outcome(argv, code, out, err, context: str = "") -> None:
    what = f"mjcoop {' '.join(argv)}\nstatus {code}\nstderr: {err}\n{context}"
    assert "Traceback" not in err and "Traceback" not in out, what
    assert code in (0, 2, 3), what
    if code != 0:
        assert len(err.splitlines()) == 1 and err.endswith("\n"), what
        assert err.startswith("mjcoop") and "error:" in err, what
        assert out == "", what
        return
    # a run that succeeded: one "wrote FILE" line per output file, then its warnings
    assert all(line.startswith(("mjcoop: warning: ", "wrote ")) for line in err.splitlines()), what
    if "--json" in argv:
        doc = json.loads(out, parse_constant=_no_constant)
        assert isinstance(doc, dict), what
    else:
        assert "nan" not in out.lower().replace("n/a", ""), what
        assert "inf " not in out.lower(), what


_counter = itertools.count()


# -- scenario files -----------------------------------------------------------------------


@st.composite
def field_value(draw, path: str):
    rng = FIELDS[path]
    kind = draw(st.sampled_from(["odd", "odd", "inside", "inside", "inside", "edge", "float"]))
    if kind == "odd":
        return draw(st.sampled_from(ODD_VALUES))
    if kind == "edge":
        return draw(st.sampled_from([rng.lo, rng.hi, -rng.hi, 2 * rng.hi + 1]))
    if kind == "float":
        return draw(st.floats(allow_nan=True, allow_infinity=True))
    if rng.integer:
        return draw(st.integers(int(rng.lo), min(int(rng.hi), 2**31)))
    lo = max(rng.lo, -1e6)
    return draw(st.floats(lo, min(rng.hi, 1e6), exclude_min=rng.lo_open))


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


@st.composite
def scenario_doc(draw):
    doc: dict = {}
    for path in draw(st.lists(st.sampled_from(PATHS), max_size=4, unique=True)):
        set_path(doc, path, draw(field_value(path)))
    extra = draw(st.sampled_from([None, "controller", "road", "hil", "unknown", "name"]))
    if extra == "controller":
        doc["controller"] = draw(st.sampled_from(["none", "abs", "coop", "pid", 3]))
    elif extra == "road":
        doc["road"] = draw(st.sampled_from(SURFACES))
    elif extra == "hil":
        hil = doc.setdefault("hil", {})
        if isinstance(hil, dict):
            hil["mode"] = draw(st.sampled_from(["lockstep", "realtime", "warp"]))
            hil["node"] = draw(st.sampled_from(["local", "nowhere"]))
    elif extra == "unknown":
        doc[draw(st.sampled_from(["speeed", "vehicle"]))] = draw(st.sampled_from([1, {"x": 1}]))
    elif extra == "name":
        doc["name"] = draw(st.sampled_from(["x", "", "\u00e9t\u00e9", 5]))
    mt = doc.get("max_time_s")
    if _number(mt) and 0.5 < mt <= 600.0:
        doc["max_time_s"] = 0.5  # a valid run, kept short
    elif "max_time_s" not in doc:
        doc["max_time_s"] = draw(st.sampled_from([0.3, 0.5]))
    return doc


@FUZZ
@given(doc=scenario_doc(), raw=st.sampled_from([None] * 12 + [b"\xff\xfe", b'name = "caf\xe9"\n',
                                                             b"speed_kmh = \n"]),
       json_out=st.booleans())
def test_generated_scenario_files(tmp_path, doc, raw, json_out):
    case = _case_dir(tmp_path)
    text = to_toml(doc)
    (case / "s.toml").write_bytes(text.encode() + (b"\n" + raw if raw is not None else b""))
    argv = ["brake", "--scenario", "s.toml"] + (["--json"] if json_out else [])
    code, out, err = run_case(argv, case)
    check_outcome(argv, code, out, err, context=text)
    assert not _partials(case)


def _case_dir(tmp_path):
    case = tmp_path / f"case{next(_counter)}"
    case.mkdir()
    return case


def _partials(d) -> list[str]:
    return [p.name for p in d.rglob("*") if ".partial-" in p.name]


# -- argument lists ------------------------------------------------------------------------


def _flag(name, values):
    return st.tuples(st.just(name), st.sampled_from(values)).map(list)


RUN_FLAGS = [
    _flag("--speed", NUMBER_TEXTS),
    _flag("--road", SURFACES),
    _flag("--demand", NUMBER_TEXTS),
    _flag("--controller", ["none", "abs", "coop", "pid"]),
    _flag("--hil-node", ["local", "nowhere"]),
    _flag("--hil-interface", ["virtual", "nosuch", "kvaser", "socketcand", "pcan", ""]),
    _flag("--hil-cycle-ms", ["5", "10", "7.5", "0", "nan", "inf", "1e308", "-5"]),
    _flag("--hil-seed", ["0", "-1", str(2**63), str(BIG), "x"]),
    _flag("--hil-noise-bar", NUMBER_TEXTS),
    _flag("--hil-drop-rate", ["0", "0.2", "1", "1.5", "nan", "-0.1"]),
    _flag("--hil-delay-ms", ["0", "20", "inf", "nan", "1e308", "-1"]),
    _flag("--hil-fault-end", ["0", "0.2", "1e308", "inf", "nan"]),
    _flag("--hil-restart-at", ["0.1", "1e308", "nan", "-1"]),
    _flag("--hil-bus-arg", ["port=99999", "host=", "x", "port=0"]),
    _flag("--hil-log", ["run.blf", "run.asc", "run.txt", "missingdir/x.blf", "", "."]),
    _flag("--trace", ["run.csv", "run.txt", "missingdir/x.csv", ".", "run.parquet", "run.mf4",
                      "run.mat", "run.MF4"]),
    st.just(["--json"]),
]
OTHER_COMMANDS = st.sampled_from([
    ["table", "--speed", "0"], ["table", "--speed", "nan"], ["table", "--speed", str(BIG)],
    ["bench", "--steps", "10"], ["bench", "--steps", str(BIG)], ["bench", "--steps", "x"],
    ["bench", "--repeats", "0"], ["bench", "--repeats", str(BIG)], ["bench", "--repeats", "1.5"],
    ["bench", "--hil", "realtime", "--duration", "inf"], ["bode", "--out", "a/b/c"],
    ["hil", "hub", "--port", "-1"], ["hil", "hub", "--port", "70000"],
    ["compare", "--out", "newdir", "--speed", "nan"], ["brake", "--nonsense"], [],
])


@st.composite
def argument_list(draw):
    if draw(st.integers(0, 4)) == 0:
        return draw(OTHER_COMMANDS)
    command = draw(st.sampled_from(["brake", "brake", "brake", "compare"]))
    flags = draw(st.lists(st.one_of(RUN_FLAGS), max_size=5))
    hil = draw(st.sampled_from([[], [], ["--hil", "lockstep"], ["--hil", "lockstep"],
                                ["--hil", "realtime"], ["--hil", "warp"]]))
    return [command, "--scenario", "short.toml", *hil, *itertools.chain.from_iterable(flags)]


@FUZZ
@given(argv=argument_list())
def test_generated_argument_lists(tmp_path, argv):
    case = _case_dir(tmp_path)
    (case / "short.toml").write_text("max_time_s = 0.3\n")
    code, out, err = run_case(argv, case)
    check_outcome(argv, code, out, err)
    assert not _partials(case)
    if code != 0:  # refused or diverged: no output of any kind, no directory made
        assert [p.name for p in case.iterdir()] == ["short.toml"], argv
