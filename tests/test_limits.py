"""Bounded input and output (issue 13 items 5-7): scenario files (regular files, a size cap),
TOML nesting (file, --set, dict), --set length, unused-key warnings summarized, metadata.json
and fmu_messages.log capped; FMI Warning statuses logged; progress lines without a TTY;
``build NAME`` and ``--overwrite`` without ``--out``. Each limit is named in its message.

Sizes are simulated (sparse files, small caps set by the test): nothing big is written."""
from __future__ import annotations

import contextlib
import io
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from cosim_util import ROOT_DIR, fixture_fmus, loop_toml, write  # noqa: F401
from pppauv_cosim.cli import main


def cli(*args):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main([str(a) for a in args])
    return rc, out.getvalue(), err.getvalue()


def one_error_line(rc, err, *needles):
    assert rc == 2, (rc, err)
    assert "internal error" not in err and "Traceback" not in err, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("error: ")]
    assert len(errors) == 1, err
    assert all(ln.startswith(("error: ", "warning: ")) for ln in lines), err
    for n in needles:
        assert n in errors[0], errors[0]
    return errors[0]


def _limited(cmd, timeout=60):
    """Run a CLI subprocess with 3 GB of address space (an unbounded read dies instead of
    taking the machine) and a timeout."""
    import resource

    def cap():
        resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))

    return subprocess.run([sys.executable, "-m", "pppauv_cosim.cli", *map(str, cmd)],
                          capture_output=True, text=True, timeout=timeout, preexec_fn=cap,
                          cwd=ROOT_DIR)


# ----------------------------------------------------------------------------------------------
# scenario files


def test_a_device_is_not_read_as_a_scenario():
    r = _limited(["check", "/dev/zero"])
    one_error_line(r.returncode, r.stderr, "/dev/zero", "not a regular file")


def test_a_huge_scenario_file_is_refused_before_it_is_read(tmp_path, monkeypatch):
    big = tmp_path / "big.toml"
    with open(big, "wb") as fh:                  # sparse: 5 GB that take no room
        fh.truncate(5 << 30)
    r = _limited(["check", big], timeout=30)
    one_error_line(r.returncode, r.stderr, "big.toml", "MAX_SCENARIO_BYTES",
                   "PPPAUV_MAX_SCENARIO_BYTES")
    small = tmp_path / "small.toml"
    small.write_text("# a comment\n" * 100)
    monkeypatch.setenv("PPPAUV_MAX_SCENARIO_BYTES", "100")
    rc, _, err = cli("check", small)
    one_error_line(rc, err, "MAX_SCENARIO_BYTES")


@pytest.mark.parametrize("text", [
    "a = " + "[" * 3000 + "]" * 3000 + "\n",
    "a = " + "{b = " * 3000 + "1" + "}" * 3000 + "\n",
    "a" + ".b" * 3000 + " = 1\n",
])
def test_deeply_nested_toml_files_are_setup_errors(tmp_path, text):
    p = tmp_path / "deep.toml"
    p.write_text(text)
    rc, _, err = cli("check", p)
    one_error_line(rc, err, "deep.toml", "MAX_TOML_DEPTH")


@pytest.mark.parametrize("override", [
    "simulation.x=" + "[" * 3000 + "]" * 3000,
    "a" + ".b" * 3000 + "=1",
    "simulation.x=" + "{b = " * 3000 + "1" + "}" * 3000,
])
def test_deeply_nested_overrides_are_setup_errors(fixture_fmus, tmp_path, override):
    p = write(tmp_path, loop_toml(fixture_fmus, tmp_path / "runs"))
    rc, _, err = cli("check", p, "--set", override)
    one_error_line(rc, err, "MAX_TOML_DEPTH")


def test_a_long_override_is_refused(fixture_fmus, tmp_path):
    p = write(tmp_path, loop_toml(fixture_fmus, tmp_path / "runs"))
    rc, _, err = cli("check", p, "--set", "description=\"" + "x" * 100000 + "\"")
    line = one_error_line(rc, err, "MAX_SET_LENGTH")
    assert len(line) < 400, line


def test_a_deep_dict_is_a_setup_error():
    from pppauv_cosim.errors import ScenarioError
    from pppauv_cosim.setup.scenario import load_scenario

    d = {}
    cur = d
    for _ in range(5000):
        cur["x"] = {}
        cur = cur["x"]
    with pytest.raises(ScenarioError, match="MAX_TOML_DEPTH"):
        load_scenario({"simulation": d})


def test_the_shipped_scenarios_are_within_the_limits():
    from pppauv_cosim import limits
    from pppauv_cosim.setup.scenario import read_toml

    for f in sorted((ROOT_DIR / "scenarios").glob("*.toml")):
        data = read_toml(f, str(f))
        assert limits.depth(data, 0) <= limits.get("MAX_TOML_DEPTH") // 2, f


# ----------------------------------------------------------------------------------------------
# warnings and metadata


def _unused(fx, tmp_path, n):
    extra = "".join(f'unused{i} = "{fx["FixtureGain"]}"\n' for i in range(n))
    text = loop_toml(fx, tmp_path / "runs").replace("[fmus]\n", "[fmus]\n" + extra, 1)
    return write(tmp_path, text)


def test_many_unused_keys_give_a_summary_not_a_line_each(fixture_fmus, tmp_path):
    p = _unused(fixture_fmus, tmp_path, 100)
    rc, _, err = cli(p, "-q", "--no-postprocess", "--out", tmp_path / "run")
    assert rc == 0, err
    lines = [ln for ln in err.splitlines() if ln.startswith("warning:")]
    meta = json.loads((tmp_path / "run" / "metadata.json").read_text())
    total = len(meta["warnings"])                 # all of them are kept there
    assert sum("not used by any instance" in w for w in meta["warnings"]) == 100
    assert len(lines) == 21, err
    assert f"and {total - 20} more" in lines[-1] and "MAX_WARNINGS_SHOWN" in lines[-1], lines[-1]


def test_metadata_json_is_capped(fixture_fmus, tmp_path, monkeypatch):
    monkeypatch.setenv("PPPAUV_MAX_METADATA_BYTES", "30000")
    p = _unused(fixture_fmus, tmp_path, 400)
    rc, _, err = cli(p, "-q", "--no-postprocess", "--out", tmp_path / "run")
    assert rc == 0, err
    path = tmp_path / "run" / "metadata.json"
    meta = json.loads(path.read_text())
    assert path.stat().st_size <= 30000, path.stat().st_size
    assert meta["warnings_omitted"] >= 400 - 20 and len(meta["warnings"]) == 20
    assert "MAX_METADATA_BYTES" in meta["truncated"]
    assert meta["resolved_scenario_sha256"]


# ----------------------------------------------------------------------------------------------
# FMU messages and warnings


CHATTY = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class FixtureChatty(Fmi2Slave):
    description = "test fixture: logs a long message every step"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.y = 0.0
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        self.y = current_time
        self.log("chatty " + "x" * 1000)
        return True
'''


@pytest.fixture(scope="module")
def chatty(tmp_path_factory):
    d = tmp_path_factory.mktemp("chatty")
    (d / "fixture_chatty.py").write_text(textwrap.dedent(CHATTY))
    subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", "fixture_chatty.py",
                    "-d", str(d)], cwd=d, check=True, capture_output=True, timeout=120)
    return d / "FixtureChatty.fmu"


@pytest.mark.parametrize("mode", ["worker", "in-process"])
def test_fmu_messages_log_is_capped_with_a_note(chatty, tmp_path, monkeypatch, mode):
    monkeypatch.setenv("PPPAUV_MAX_FMU_LOG_BYTES", "20000")
    p = write(tmp_path, f"""
        [simulation]
        stop = 10.0
        step = 0.1
        [fmus]
        chatty = "{chatty}"
        [instances.c]
        fmu = "chatty"
        [outputs]
        directory = "{tmp_path / 'runs'}"
        """)
    rc, _, err = cli(p, "-q", "--no-postprocess", "--out", tmp_path / "run",
                     *(["--in-process"] if mode == "in-process" else []))
    assert rc == 0, err
    log = tmp_path / "run" / "fmu_messages.log"
    assert log.stat().st_size <= 20000 + 1000
    text = log.read_text()
    assert "truncated here" in text and "PPPAUV_MAX_FMU_LOG_BYTES" in text
    status = json.loads((tmp_path / "run" / "status.json").read_text())
    assert status["fmu_messages_dropped"] > 50, status


def test_an_fmi_warning_from_a_getter_is_logged_with_instance_and_call(fixture_fmus, tmp_path,
                                                                       monkeypatch):
    """fmi2GetReal of 'ctrl' returns fmi2Warning (the status is injected at the ctypes call):
    the run goes on, fmu_messages.log, status.json and the warnings name instance and call."""
    from pppauv_cosim.execution import slots

    orig = slots.Slot.finalize

    def finalize(self, fmu):
        orig(self, fmu)
        if self.name != "ctrl":
            return
        real = self.get_fns["R"]

        def warn_get(comp, vr, n, buf):
            real(comp, vr, n, buf)
            return 1                      # fmi2Warning

        self.outs = [(warn_get if fn is real else fn, *rest) for fn, *rest in self.outs]

    monkeypatch.setattr(slots.Slot, "finalize", finalize)
    p = write(tmp_path, loop_toml(fixture_fmus, tmp_path / "runs"))
    rc, _, err = cli(p, "-q", "--no-postprocess", "--in-process", "--out", tmp_path / "run")
    assert rc == 0, err
    assert "ctrl (FixtureGain): fmi2GetReal returned fmi2Warning" in err, err
    log = (tmp_path / "run" / "fmu_messages.log").read_text()
    assert "ctrl: [WARNING] fmi2GetReal returned fmi2Warning at t = " in log, log
    status = json.loads((tmp_path / "run" / "status.json").read_text())
    assert status["status"] == "ok"
    assert status["fmi_warnings"]["ctrl"]["fmi2GetReal"] >= 10


# ----------------------------------------------------------------------------------------------
# progress and small CLI things


def _slow(fx, tmp_path):
    return write(tmp_path, loop_toml(fx, tmp_path / "runs").replace("stop = 1.0", "stop = 600.0"))


@pytest.mark.parametrize("mode", ["worker", "in-process"])
def test_progress_lines_without_a_tty(fixture_fmus, tmp_path, mode):
    p = _slow(fixture_fmus, tmp_path)
    env = dict(os.environ, PPPAUV_PROGRESS_SECONDS="0.05")
    extra = ["--in-process"] if mode == "in-process" else []
    r = subprocess.run([sys.executable, "-m", "pppauv_cosim.cli", str(p), "--no-postprocess",
                        "--out", str(tmp_path / "a"), *extra], capture_output=True, text=True,
                       timeout=120, env=env, cwd=ROOT_DIR)
    assert r.returncode == 0, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("progress: ")]
    assert lines, r.stderr
    assert " / 600 s (" in lines[0] and "simulated s per wall s, ETA" in lines[0], lines[0]
    q = subprocess.run([sys.executable, "-m", "pppauv_cosim.cli", str(p), "--no-postprocess",
                        "-q", "--out", str(tmp_path / "b"), *extra], capture_output=True,
                       text=True, timeout=120, env=env, cwd=ROOT_DIR)
    assert q.returncode == 0 and "progress:" not in q.stderr, q.stderr


def test_build_with_an_unknown_name_is_one_clean_line(tmp_path):
    rc, out, err = cli("build", "Foo", "--out", tmp_path)
    assert rc == 2, (rc, err)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: unknown built-in FMU 'Foo'"), err
    assert '"' not in lines[0] and "''" not in lines[0], lines[0]


def test_overwrite_without_out_is_a_warning(fixture_fmus, tmp_path):
    p = write(tmp_path, loop_toml(fixture_fmus, tmp_path / "runs"))
    rc, _, err = cli(p, "-q", "--no-postprocess", "--overwrite")
    assert rc == 0, err
    assert "warning: --overwrite has no effect without --out" in err, err


def test_every_limit_is_in_the_readme():
    from pppauv_cosim import limits

    text = (ROOT_DIR / "README.md").read_text(encoding="utf-8")
    assert "## Limits" in text
    assert limits.table_markdown() in text, "README's Limits table is out of date"


def test_an_fmi_warning_from_a_setup_call_is_logged(fixture_fmus, tmp_path, monkeypatch):
    """fmi2EnterInitializationMode (called through fmpy, which ignores a warning) returns
    fmi2Warning: logged and counted like a warning in the loop."""
    import ctypes

    from pppauv_cosim.execution import slots

    orig = slots.Slot.finalize

    def finalize(self, fmu):
        orig(self, fmu)
        if self.name != "plant":
            return
        real = fmu._functions["fmi2EnterInitializationMode"]

        class Warn:
            restype = ctypes.c_int
            argnames, argtypes = real.argnames, real.argtypes

            def __call__(self, *args):
                real(*args)
                return 1

        fmu._functions["fmi2EnterInitializationMode"] = Warn()

    monkeypatch.setattr(slots.Slot, "finalize", finalize)
    p = write(tmp_path, loop_toml(fixture_fmus, tmp_path / "runs"))
    rc, _, err = cli(p, "-q", "--no-postprocess", "--in-process", "--out", tmp_path / "run")
    assert rc == 0, err
    assert "plant (FixtureIntegrator): fmi2EnterInitializationMode returned fmi2Warning 1 " \
           "time (first at t = 0.0)" in err, err
    status = json.loads((tmp_path / "run" / "status.json").read_text())
    assert status["fmi_warnings"] == {"plant": {"fmi2EnterInitializationMode": 1}}
