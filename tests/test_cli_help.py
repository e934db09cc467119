"""What a user sees of the command line: --version, the top-level help (run options, exit
codes, examples, one line per subcommand), refused --real-time 0, --set errors attributed to
--set, the scenario list, no internal references in user-facing text."""
from __future__ import annotations

import re

import pytest

from pppauv_cosim import __version__, cli
from pppauv_cosim.cli import main


def test_version(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"pppauv-cosim {__version__}"


def test_top_level_help_has_run_options_exit_codes_examples_and_one_line_per_command(
        capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "80")          # a standard terminal
    assert main(["--help"]) == 0
    text = capsys.readouterr().out
    for opt in ("--set KEY=VALUE", "--stop T", "--out DIR", "--quiet", "--animate",
                "--real-time [FACTOR]", "--in-process", "--no-plots"):
        assert opt in text, opt
    assert "exit status: 0 ok, 1 the run failed" in text and "130 interrupted" in text
    examples = text.split("examples:\n")[1].split("\n\n")[0].splitlines()
    assert len(examples) == 2 and all(e.strip().startswith("pppauv-cosim ") for e in examples)
    commands = text.split("commands:\n")[1].split("\n\n")[0].splitlines()
    assert [ln.split()[0] for ln in commands] == list(cli.SUBCOMMANDS)    # one line each
    assert "see `" not in text                   # no placeholder lines


def test_help_and_messages_carry_no_issue_numbers(capsys):
    assert main(["--help"]) == 0
    assert main(["scenarios"]) == 0
    text = capsys.readouterr().out
    assert not re.search(r"\bissue \d", text, re.I)


@pytest.mark.parametrize("value", ["0", "-1", "inf"])
def test_real_time_zero_is_refused_with_one_line(value, capsys, tmp_path):
    assert main(["scenarios/formation.toml", "--real-time", value]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--real-time" in err and "unpaced run" in err


def test_set_errors_name_the_set_and_a_set_fix(capsys):
    assert main(["check", "scenarios/formation.toml", "--set", "formation.folowers=3"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: --set formation.folowers=3 (scenarios/formation.toml): ")
    assert err.endswith("did you mean 'followers'? (--set formation.followers=3)")
    assert main(["check", "scenarios/formation.toml", "--set", "simulation.stop=abc"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: --set simulation.stop=abc (") and "\n" not in err
    assert err.endswith("write e.g. --set simulation.stop=1500.0")


def test_scenario_list_keeps_whole_words(capsys):
    from pppauv_cosim.fmus.sources import scenarios_dir

    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    words = set(re.findall(r"[\w-]+", out))
    for f in scenarios_dir().glob("*.toml"):
        desc = cli._description(f)
        assert desc and set(re.findall(r"[\w-]+", desc)) <= words, f.name   # nothing cut


def test_spec_references_point_to_a_shipped_file(capsys):
    from pppauv_cosim.fmus.sources import spec_path

    assert main(["--help"]) == 0
    text = capsys.readouterr().out
    assert f"'SPEC §N' in messages: the specification shipped with the package, {spec_path()}" \
        in text
    assert "## 9. Robust-product requirements" in spec_path().read_text(encoding="utf-8")



def test_output_into_a_closed_pipe_is_no_error(monkeypatch, capsys):
    import io

    class ClosedPipe(io.StringIO):
        def write(self, text):
            raise BrokenPipeError(32, "Broken pipe")

    monkeypatch.setattr("sys.stdout", ClosedPipe())
    assert main(["scenarios"]) == 0              # `pppauv-cosim scenarios | head -n 1`
    assert capsys.readouterr().err == ""


def test_the_help_examples_pass_the_setup_checks(capsys):
    import shlex

    from cosim_util import ROOT_DIR

    examples = cli.EXAMPLES.split("examples:\n")[1].split("\n\n")[0].splitlines()
    for line in examples:
        args = shlex.split(line.strip().split("   ")[0])       # the command, not its comment
        args = [a.replace("scenarios/", f"{ROOT_DIR}/scenarios/", 1) for a in args[1:]]
        assert main(["check", *args, "-q"]) == 0, line
