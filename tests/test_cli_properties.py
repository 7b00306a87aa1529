"""Property-based tests (hypothesis): the CLI driven with generated arguments and generated
broken files. Whatever comes, every command exits 0, 2 or 3 with no traceback, leaves no
file behind when it fails, and never changes its inputs.

Examples are few and files small, so each test takes a few seconds."""

from __future__ import annotations

import hashlib
import pathlib
import shutil
import tempfile

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from falconlfd.cli import main
from falconlfd.demonstrator import MinimumJerkReach, scripted_demonstration
from falconlfd.fitting import fit_trajectory
from falconlfd.storage import DemonstrationRecorder, save_demonstration, save_trajectory

SETTINGS = settings(max_examples=25, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

#: Numbers a user may type: sane ones, zero, negatives, huge, tiny, NaN, infinities.
numbers = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=64),
                    st.sampled_from([0.0, -1.0, 1e-300, 1e300, 0.05, 1.0, 2.0, 500.0, 1000.0]))


def _text(x: float) -> str:
    return repr(float(x))


@pytest.fixture(scope="module")
def originals(tmp_path_factory):
    d = tmp_path_factory.mktemp("prop")
    reach = MinimumJerkReach((0.005, -0.03, 0.11), (0.0, 0.02, 0.13), 0.4, t_start=0.2, seed=5)
    demo, _ = scripted_demonstration(reach, idle_before=0.2, idle_after=0.2, seed=6)
    save_demonstration(demo, d / "demo.h5")
    save_trajectory(fit_trajectory(demo, rest_to_rest=True), d / "traj.h5", source=demo)
    # a short approach: a small run log (show and export of it run for every example below)
    assert main(["replay", str(d / "traj.h5"), "-o", str(d / "run.h5"), "--settle", "0",
                 "--approach", "0.5"]) == 0
    rec = DemonstrationRecorder(d / "rec.h5")
    for i in range(50):
        rec.append(float(demo.t[i]), demo.ticks[i], 0)
    rec.flush()
    rec._fh.close()  # a crashed recording: the journal stays, unlocked
    return d


def _digests(d: pathlib.Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in d.iterdir() if p.is_file()}


def flat_err(err: str) -> str:
    return " ".join(err.replace("│", " ").replace("╭", " ").replace("╰", " ").replace("─", "").split())


def _check(capsys, argv, work: pathlib.Path, outputs: list[str], codes=(0, 2, 3)) -> int:
    """Run the CLI in ``work``; the guarantees every run keeps."""
    before = _digests(work)
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert code in codes, (argv, code, err)
    event(f"{argv[0]} exit {code}" + (f": {flat_err(err)[-90:]}" if code == 2 else ""))
    assert "Traceback" not in out + err, err
    after = _digests(work)
    for name, h in before.items():  # the inputs are unchanged
        assert after.get(name) == h, (argv, name)
    if code != 0:  # nothing left behind on failure (a failed run of a device keeps its log: code 3)
        new = set(after) - set(before)
        if code == 2:
            assert not new, (argv, new, err)
    assert not [p for p in work.iterdir() if p.name.endswith(".tmp")]
    del outputs
    return code


@pytest.fixture
def work(originals):
    d = pathlib.Path(tempfile.mkdtemp(prefix="falconlfd-prop-"))
    yield d, originals
    shutil.rmtree(d, ignore_errors=True)


def options(sane: dict):
    """All options in their sane ranges, or one of them replaced by anything a user can type."""
    return st.tuples(st.fixed_dictionaries({k: st.floats(lo, hi) for k, (lo, hi) in sane.items()}),
                     st.one_of(st.none(), st.tuples(st.sampled_from(sorted(sane)), numbers)))


def _args(drawn) -> list[str]:
    values, wild = drawn
    if wild is not None:
        values = dict(values, **{wild[0]: wild[1]})
    return [a for k, v in sorted(values.items()) for a in (k, _text(v))]


@SETTINGS
@given(opts=options({"--rate": (10, 2000), "--max-gap": (0.002, 0.5), "--margin": (0, 1),
                     "--idle-threshold": (1e-4, 0.01)}),
       smoothing=st.sampled_from(["auto", "auto", "gcv", "p=0.5", "p=2", "lambda=-1", "noise=0", "noise=1e-5",
                                  "x", ""]))
def test_fit_with_generated_options(capsys, work, opts, smoothing):
    d, orig = work
    for p in d.iterdir():
        p.unlink()
    shutil.copy(orig / "demo.h5", d / "demo.h5")
    _check(capsys, ["fit", d / "demo.h5", "-o", d / "t.h5", "--csv", d / "t.csv", *_args(opts),
                    "--smoothing", smoothing], d, ["t.h5", "t.csv"], codes=(0, 2))


@SETTINGS
@given(opts=options({"--approach": (0, 2), "--settle": (0, 0.5), "--speed-limit": (0.05, 1.0)}),
       payload=st.sampled_from(["none", "+10g@0.1", "+10g@0.1,-10g@0.3", "+10g@50", "-10g@0.1", "+g@1",
                                "+1e3g@0.1", "+10g@0.1,,", "10@1"]),
       controller=st.sampled_from(["adaptive", "pd", "computed_torque"]))
def test_replay_with_generated_options(capsys, work, opts, payload, controller):
    d, orig = work
    for p in d.iterdir():
        p.unlink()
    shutil.copy(orig / "traj.h5", d / "traj.h5")
    _check(capsys, ["replay", d / "traj.h5", "-o", d / "r.h5", *_args(opts), "--payload", payload,
                    "--controller", controller], d, ["r.h5"])


# ---- generated broken files -----------------------------------------------------------------
TRAJ_FIELDS = ["t", "x", "xd", "xdd", "q", "qd", "qdd"]
damage = st.tuples(
    st.sampled_from(["trajectory", "demonstration"]),
    st.sampled_from(TRAJ_FIELDS + ["ticks", "buttons", "@rate", "@meta", "@n_samples", "/format",
                                   "/schema_version", "/kind"]),
    st.sampled_from(["scale", "poke", "truncate", "delete", "text", "reshape"]),
    numbers,
    st.integers(min_value=0, max_value=10_000),
)


def _break(path: pathlib.Path, dmg) -> None:
    group, field, op, value, row = dmg
    with h5py.File(path, "r+") as f:
        if field.startswith("/"):
            key = field[1:]
            if op == "delete":
                del f.attrs[key]
            else:
                f.attrs[key] = value if op != "text" else "garbage"
            return
        if group not in f:
            return
        g = f[group]
        if field.startswith("@"):
            key = field[1:]
            if op == "delete" and key in g.attrs:
                del g.attrs[key]
            else:
                g.attrs[key] = "{not json" if op == "text" else value
            return
        if field not in g:
            return
        data = g[field][()]
        del g[field]
        if op == "delete":
            return
        if op == "text":
            g[field] = np.array([b"x"] * len(data))
        elif op == "truncate":
            g[field] = data[: row % max(len(data), 1)]
        elif op == "reshape":
            g[field] = data.reshape(len(data), -1)[:, :1] if data.ndim > 1 else data[:, None]
        elif op == "scale":
            with np.errstate(all="ignore"):
                g[field] = (data * value).astype(data.dtype) if data.dtype.kind == "f" else data
        else:
            arr = data.astype(float) if data.dtype.kind != "f" else data.copy()
            arr.reshape(-1)[row % arr.size] = value
            g[field] = arr


@SETTINGS
@given(dmg=damage)
def test_broken_trajectory_files(capsys, work, dmg):
    d, orig = work
    for p in d.iterdir():
        p.unlink()
    shutil.copy(orig / "traj.h5", d / "bad.h5")
    _break(d / "bad.h5", dmg)
    _check(capsys, ["show", d / "bad.h5"], d, [], codes=(0, 2))
    _check(capsys, ["export", d / "bad.h5", "-o", d / "x.csv"], d, ["x.csv"], codes=(0, 2))
    _check(capsys, ["fit", d / "bad.h5", "-o", d / "f.h5"], d, ["f.h5"], codes=(0, 2))
    _check(capsys, ["replay", d / "bad.h5", "-o", d / "r.h5", "--settle", "0", "--approach", "0.5"], d,
           ["r.h5"])


run_damage = st.tuples(st.sampled_from(["t", "x", "gamma_hat", "tau", "phase", "@dt", "@start_index",
                                        "@realtime", "@format", "@meta.torque_limit", "@meta.start_gap",
                                        "@meta.stop_reason", "@meta.mode"]),
                       st.sampled_from(["poke", "delete", "truncate", "text"]), numbers,
                       st.integers(min_value=0, max_value=5000))


@SETTINGS
@given(dmg=run_damage)
def test_broken_run_logs(capsys, work, dmg):
    d, orig = work
    for p in d.iterdir():
        p.unlink()
    shutil.copy(orig / "run.h5", d / "bad.run.h5")
    field, op, value, row = dmg
    with h5py.File(d / "bad.run.h5", "r+") as f:
        if field.startswith("@"):
            key = field[1:]
            if op == "delete":
                if key in f.attrs:
                    del f.attrs[key]
            else:
                f.attrs[key] = "garbage" if op == "text" else value
        else:
            data = f[field][()]
            del f[field]
            if op == "poke":
                arr = data.astype(float)
                arr.reshape(-1)[row % arr.size] = value
                f[field] = arr
            elif op == "truncate":
                f[field] = data[: row % len(data)]
            elif op == "text":
                f[field] = np.array([b"x"] * 3)
    _check(capsys, ["show", d / "bad.run.h5"], d, [], codes=(0, 2))
    _check(capsys, ["export", d / "bad.run.h5", "-o", d / "x.csv"], d, ["x.csv"], codes=(0, 2))


@SETTINGS
@given(cut=st.integers(min_value=0, max_value=4000), junk=st.binary(max_size=64),
       where=st.integers(min_value=0, max_value=4000))
def test_broken_journals(capsys, work, cut, junk, where):
    d, orig = work
    for p in d.iterdir():
        p.unlink()
    raw = (orig / "rec.h5.journal").read_bytes()
    raw = raw[:cut] if cut < len(raw) else raw
    w = min(where, len(raw))
    (d / "rec.h5.journal").write_bytes(raw[:w] + junk + raw[w + len(junk):])
    code = _check(capsys, ["recover", d / "rec.h5.journal", "--keep-journal"], d, ["rec.h5"], codes=(0, 2))
    if code == 0:
        assert main(["show", str(d / "rec.h5")]) == 0
        capsys.readouterr()


@settings(max_examples=10, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(opts=options({"--duration": (0.05, 0.6), "--reach-duration": (0.1, 0.4),
                     "--wait-timeout": (2.0, 5.0)}),
       fault=st.sampled_from([None, "drop@0.1", "stall@0.2,unstall@0.25", "unplug@9", "melt@0.1", "drop@-1"]))
def test_record_with_generated_options(capsys, work, opts, fault):
    d, _ = work
    for p in d.iterdir():
        p.unlink()
    extra = ["--fault", fault] if fault else []
    code = _check(capsys, ["record", "--device", "emulated", "-o", d / "d.h5", "--log", d / "l.h5",
                           *_args(opts), *extra], d, ["d.h5", "l.h5"])
    if code == 0:
        assert main(["show", str(d / "d.h5")]) == 0 and main(["show", str(d / "l.h5")]) == 0
        capsys.readouterr()


# ---- the commands built beside fit and replay ------------------------------------------------
#: Text a user may type where a number or a point is expected.
number_text = st.one_of(numbers.map(_text), st.sampled_from(["", "x", "1e", "--", "0x10", " 1 "]))
point_text = st.one_of(
    st.tuples(st.floats(-0.03, 0.03), st.floats(-0.03, 0.03), st.floats(0.09, 0.15)).map(
        lambda p: ",".join(_text(v) for v in p)),
    st.lists(number_text, min_size=1, max_size=4).map(",".join))


@pytest.fixture(scope="module")
def second(originals):
    """A second demonstration of the task in ``originals`` (a ProMP needs two)."""
    reach = MinimumJerkReach((0.005, -0.03, 0.11), (0.0, 0.02, 0.134), 0.4, t_start=0.2, seed=7)
    demo, _ = scripted_demonstration(reach, idle_before=0.2, idle_after=0.2, seed=8)
    save_trajectory(fit_trajectory(demo, rest_to_rest=True), originals / "traj2.h5", source=demo)
    return originals / "traj2.h5"


@settings(max_examples=12, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(cmd=st.sampled_from(["retarget", "rescale", "promp"]), a=point_text, b=point_text,
       value=number_text, phase=number_text, existing=st.booleans(), force=st.booleans())
def test_primitives_with_generated_values(capsys, work, second, cmd, a, b, value, phase, existing, force):
    d, orig = work
    for p in d.iterdir():
        p.unlink()
    shutil.copy(orig / "traj.h5", d / "traj.h5")
    shutil.copy(second, d / "traj2.h5")
    if existing:
        (d / "o.h5").write_bytes(b"an earlier output")
    extra = ["--force"] if force else []
    if cmd == "retarget":
        argv = ["retarget", d / "traj.h5", "--start", a, "--goal", b, "--duration", value]
    elif cmd == "rescale":
        argv = ["rescale", d / "traj.h5", "--speed", value, "--mode-speed", phase]
    else:
        argv = ["promp", d / "traj.h5", d / "traj2.h5", "--via", f"{phase}:{a}"]
    code = _check(capsys, [*argv, "-o", d / "o.h5", *extra], d, ["o.h5"], codes=(0, 2))
    if existing and not force:
        assert code == 2 and (d / "o.h5").read_bytes() == b"an earlier output"
    if code == 0:
        assert main(["show", str(d / "o.h5")]) == 0
        capsys.readouterr()


#: A comma-separated list with at least one value no study can take.
bad_list = st.tuples(st.lists(st.sampled_from(["0", "1", "0.5"]), max_size=2, unique=True),
                     st.sampled_from(["nan", "inf", "-inf", "-1", "1e9", "1e300", "x", ""])).map(
    lambda t: ",".join([*t[0], t[1]]) if t[1] else ",".join(t[0]) + ",,")


@settings(max_examples=12, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(opt=st.sampled_from(["--toys", "--mismatch", "--noise"]), text=bad_list,
       other=st.one_of(st.none(), st.tuples(st.sampled_from(["--identify-duration", "--workers", "--seeds"]),
                                            number_text)))
def test_study_refuses_generated_values_before_any_work(capsys, work, opt, text, other):
    d, _ = work
    extra = [] if other is None else list(other)
    _check(capsys, ["study", "robustness", "-o", d / "s", opt, text, *extra], d, [], codes=(2,))
    assert not (d / "s").exists()


@settings(max_examples=8, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(opt=st.sampled_from(["--duration", "--mismatch", "--seed"]),
       value=st.one_of(st.sampled_from(["nan", "inf", "-1", "1e9", "1e300", "x", "", "61", "4"]),
                       st.floats(allow_nan=True).filter(lambda v: not 0 <= v <= 60).map(_text)))
def test_identify_refuses_generated_values_before_the_device(capsys, work, opt, value):
    d, _ = work
    _check(capsys, ["identify", "--device", "sim", "-o", d / "p.json", opt, value], d, ["p.json"], codes=(2,))


names = st.one_of(st.text(max_size=40), st.sampled_from(["reach", "pick up", "", " ", "a/b", "..", "x" * 300,
                                                         "réach", "a\nb", "-x"]))
segments = st.one_of(st.none(), st.text(max_size=20),
                     st.tuples(st.text(alphabet="abc", min_size=0, max_size=3), numbers, numbers).map(
                         lambda s: f"{s[0]}:{_text(s[1])}-{_text(s[2])}"))


@settings(max_examples=20, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(name=names, grams=st.one_of(st.none(), numbers), seg=segments, dmg=st.one_of(st.none(), damage),
       second=st.sampled_from(["list", "show", "rename", "remove", "export"]))
def test_tasks_with_generated_names_values_and_broken_files(capsys, work, name, grams, seg, dmg, second):
    # the task library: whatever a helper types or hands over, exit 0 or 2, no traceback, the
    # trajectory untouched, nothing left in the folder after a refusal; the library stays usable
    d, orig = work
    for p in d.iterdir():
        p.unlink() if p.is_file() else shutil.rmtree(p)
    shutil.copy(orig / "traj.h5", d / "t.h5")
    if dmg is not None:
        _break(d / "t.h5", dmg)
    lib = d / "lib"
    argv = ["tasks", lib, "add", name, d / "t.h5"]
    if grams is not None:
        argv += ["--toy-grams", _text(grams)]
    if seg is not None:
        argv += ["--segment", seg]
    added = _check(capsys, argv, d, [], codes=(0, 2)) == 0
    other = {"list": ["list"], "show": ["show", name], "rename": ["rename", name, name + "2"],
             "remove": ["remove", name], "export": ["export", d / "set.zip"]}[second]
    if second == "export" and added:
        other = ["export", d / "set.zip", name]
    _check(capsys, ["tasks", lib, *other], d, [], codes=(0, 2))
    if lib.exists():
        assert _check(capsys, ["tasks", lib, "list"], d, [], codes=(0, 2)) in (0, 2)
        assert _check(capsys, ["tasks", lib, "check"], d, [], codes=(0, 1, 2)) in (0, 1, 2)


# ---- play ----------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def play_lib(originals, tmp_path_factory):
    """A library of one task in two segments (the play tests only read it)."""
    lib = tmp_path_factory.mktemp("playlib") / "lib"
    assert main(["tasks", str(lib), "add", "reach", str(originals / "traj.h5"), "--segment", "a:0-0.3",
                 "--segment", "b:0.3-0.6"]) == 0
    return lib


def _tree_digests(d: pathlib.Path) -> dict[str, str]:
    return {str(p.relative_to(d)): hashlib.sha256(p.read_bytes()).hexdigest() for p in d.rglob("*")
            if p.is_file() and not p.name.endswith(("-wal", "-shm"))}


#: ``play``'s times (s) in sane ranges (one of them may be replaced by anything).
PLAY_TIMES = {"--acceptance": (0, 0.3), "--lockout": (0, 0.5), "--debounce": (0, 0.05),
              "--refractory": (0, 2), "--stop-time": (0.05, 0.5), "--scan-interval": (0.2, 1.0)}

#: A script: switch events in the first 1.5 s, in order or not, and at times one line the file is
#: refused for (no such switch, no such event).
script_event = st.tuples(st.floats(0, 1.5), st.sampled_from([1, 2, 3]),
                         st.sampled_from(["press", "release", "stop"]))
bad_line = st.one_of(st.none(), st.none(), st.none(),
                     st.tuples(st.floats(0, 1.5), st.sampled_from([0, 99, 1]),
                               st.sampled_from(["boom", "press"])))

#: ``--until``: a session time, none or a count of tasks (a session of scripts alone ends once
#: they are spent and the grip rests: "script ended"), or a value it refuses before anything moves.
until_values = st.one_of(st.sampled_from(["0.3s", "0.8s", "1.2s"]), st.sampled_from([None, "1", "2"]),
                         st.sampled_from(["0", "0s", "-1s", "x", "", "1e9", "25h", "100001", "nan s"]))


@settings(max_examples=12, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(opts=st.one_of(options(PLAY_TIMES), st.tuples(st.fixed_dictionaries(
           {k: st.floats(lo, hi) for k, (lo, hi) in PLAY_TIMES.items()}), st.none())),
       mode=st.one_of(st.sampled_from(["momentary", "latched", "timed", "scan", "step-scan"]),
                      st.sampled_from(["momentary", "latched", "timed", "scan", "step-scan", "", "hold"])),
       controller=st.sampled_from(["adaptive", "adaptive", "pd", "computed_torque", "gravity"]),
       until=until_values,
       events=st.tuples(st.lists(script_event, max_size=8), bad_line,
                        st.sampled_from([True, True, True, False])),
       extra=st.lists(st.sampled_from([("--no-segments",), ("--no-key-up",), ("--stop-switch", "3"),
                                       ("--switch-filter", "2:acceptance=0.1"), ("--scan-rounds", "1"),
                                       ("--json",), ("--step-switch", "3")]), max_size=2, unique=True),
       tasks=st.sampled_from([[], [], ["reach"], ["nope"]]))
def test_play_with_generated_options_and_scripts(capsys, work, play_lib, opts, mode, controller, until,
                                                  events, extra, tasks):
    # a scripted session in virtual time (it ends at --until TIME or when the script is spent,
    # within a few seconds of virtual time): whatever the options and the script, exit 0 or 2, no
    # traceback, the script and the library unchanged, no session log after a refusal, a
    # readable one after a session
    d, _ = work
    for p in d.iterdir():
        p.unlink() if p.is_file() else shutil.rmtree(p)
    rows, bad, in_order = events
    rows = (sorted(rows) if in_order else rows) + ([] if bad is None else [bad])
    (d / "ev.csv").write_text("time_s,switch,event\n" + "".join(f"{t!r},{s},{k}\n" for t, s, k in rows))
    library = _tree_digests(play_lib)
    log = d / "log"
    argv = ["play", play_lib, *tasks, "--no-realtime", "--no-sound", "--no-status", "--input",
            f"script:{d / 'ev.csv'}", "--mode", mode, "--controller", controller,
            *([] if until is None else ["--until", until]), "--log", log, *_args(opts),
            *[a for e in extra for a in e]]
    code = _check(capsys, argv, d, [], codes=(0, 2))
    assert _tree_digests(play_lib) == library
    if code == 2:
        assert not log.exists()
    else:
        assert main(["show", str(log / "session.h5")]) == 0
        capsys.readouterr()
