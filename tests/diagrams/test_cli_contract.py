"""The command line's contract with scripts: help text without markup that names what the README uses, the
scenarios listing, the progress bars, the demo and the package build. Each runs the real command."""

import argparse
import os
import pty
import re
import select
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from eyehand.diagrams.cli import make_parser
from eyehand.diagrams.scenario import builtin_scenarios, load_scenario

ROOT = Path(__file__).resolve().parents[2]
MARKUP = re.compile(r"``|:(?:func|mod|class|meth|attr|data|ref):`")  # reStructuredText literals and roles


def eyehand(*args, **options):
    return subprocess.run([sys.executable, "-m", "eyehand.diagrams.cli", *args], capture_output=True, text=True,
                          **options)


def subcommands(parser=None, prefix=()):
    """Every command path of the parser tree: (), ("run",), ("bench", "vision"), ..., with its parser."""
    parser = parser or make_parser()
    yield prefix, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, child in action.choices.items():
                yield from subcommands(child, (*prefix, name))


COMMANDS = {path: parser for path, parser in subcommands()}


def help_text(path) -> str:
    """What ``eyehand PATH --help`` prints (run in this process: argparse prints it and exits 0)."""
    import contextlib
    import io

    from eyehand.diagrams.cli import main

    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit) as exit_info:
        main([*path, "--help"])
    assert exit_info.value.code == 0
    return out.getvalue()


@pytest.mark.parametrize("path", sorted(COMMANDS), ids=lambda p: " ".join(p) or "eyehand")
def test_every_help_renders_without_markup(path):
    text = help_text(path)
    assert text.startswith("usage: eyehand")
    assert not MARKUP.search(text), MARKUP.search(text).group(0)


def test_help_runs_as_a_command():
    result = eyehand("run", "--help")
    assert result.returncode == 0 and result.stdout == help_text(("run",))
    assert "exit codes: 0 the task succeeded; 1 it did not" in result.stdout


def readme_commands():
    """(command path, options) for every `eyehand ...` line of the README's code blocks."""
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```sh\n(.*?)```", text, flags=re.S)
    found = []
    for line in "\n".join(blocks).splitlines():
        line = line.split("#")[0].strip()
        if not line.startswith("eyehand "):
            continue
        words = line.split()[1:]
        path = ()
        while words and (*path, words[0]) in COMMANDS:
            path, words = (*path, words[0]), words[1:]
        if words and "|" in words[0]:  # "calibrate camera|stereo|hand-eye"
            for name in words[0].split("|"):
                found.append(((*path, name), []))
            continue
        found.append((path, [w.split("=")[0] for w in words if w.startswith("--")]))
    return found


def test_every_readme_command_exists_and_its_help_names_its_options():
    commands = readme_commands()
    assert len(commands) >= 15
    for path, options in commands:
        assert path in COMMANDS and path, f"README: eyehand {' '.join(path)} is not a command"
        text = help_text(path)
        for option in options:
            assert option in text, f"README uses {option} of eyehand {' '.join(path)}, its --help omits it"


def test_the_readme_lists_every_command():
    listed = {path for path, _ in readme_commands()}
    leaves = {path for path, parser in COMMANDS.items() if path and not any(
        isinstance(a, argparse._SubParsersAction) for a in parser._actions)}
    assert leaves - listed == set()


def test_scenarios_align_and_show_prints_a_builtin_scenario():
    lines = eyehand("scenarios").stdout.splitlines()
    names = list(builtin_scenarios())
    assert [line.split()[0] for line in lines] == names
    # Every description starts in the same column, two spaces after the longest name.
    columns = {len(line) - len(line[len(name):].lstrip()) for line, name in zip(lines, names, strict=True)}
    assert columns == {max(map(len, names)) + 2}
    shown = eyehand("scenarios", "--show", "assembly-pbvs-pi")
    assert shown.returncode == 0 and shown.stdout == builtin_scenarios()["assembly-pbvs-pi"].read_text()
    missing = eyehand("scenarios", "--show", "no-such-scenario")
    assert missing.returncode == 2 and "--show: 'no-such-scenario' is not a built-in scenario" in missing.stderr


def _on_a_terminal(*args) -> str:
    """Runs eyehand with stderr on a pseudo-terminal; returns what the terminal showed."""
    parent, child = pty.openpty()
    process = subprocess.Popen([sys.executable, "-m", "eyehand.diagrams.cli", *args], stdout=subprocess.DEVNULL,
                               stderr=child)
    os.close(child)
    shown = b""
    while True:
        ready, _, _ = select.select([parent], [], [], 120)
        if not ready:
            break
        try:
            chunk = os.read(parent, 4096)
        except OSError:  # the terminal closed: the process has exited
            break
        if not chunk:
            break
        shown += chunk
    process.wait(timeout=120)
    os.close(parent)
    return shown.decode(errors="replace")


def test_run_shows_a_tqdm_bar_on_a_terminal_and_none_in_a_log():
    args = ("run", "pick-place-truth", "--out", "{}", "--no-replay", "--set", "t_max=0.3", "--set",
            "cameras.enabled=false")
    import tempfile

    with tempfile.TemporaryDirectory() as out:
        shown = _on_a_terminal(*(a.format(out) for a in args))
        logged = eyehand(*(a.format(out) for a in args))
    # tqdm's bar: simulated seconds of the total, the phase, elapsed<remaining time.
    assert re.search(r"simulated 0\.30/0\.30 s \|.*\| approach \[\d\d:\d\d<\d\d:\d\d\]", shown), shown
    assert logged.returncode == 1 and logged.stderr == ""  # no bar, and nothing else, when not on a terminal


def test_demo_runs_a_vision_guided_assembly():
    demo = subprocess.run(["make", "-n", "demo"], cwd=ROOT, capture_output=True, text=True)
    (line,) = [line for line in demo.stdout.splitlines() if "eyehand run " in line]
    name = line.split("eyehand run ")[1].split()[0]
    scenario = load_scenario(name)
    assert scenario.task == "look_and_move" and scenario.cameras.enabled  # the vision closes the loop


def test_the_package_builds_without_warnings_and_ships_the_yaml(tmp_path):
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", str(ROOT), "-w", str(tmp_path)],
                           capture_output=True, text=True, timeout=600)
    assert build.returncode == 0, build.stderr
    assert "absent from the `packages` configuration" not in build.stdout + build.stderr
    (wheel,) = tmp_path.glob("eyehand-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    for scenario in builtin_scenarios():
        assert f"eyehand/diagrams/scenarios/{scenario}.yaml" in names
    assert "eyehand/diagrams/sweep/specs/placement-spread.yaml" in names


def test_meshcat_option_says_where_to_watch(tmp_path):
    result = eyehand("run", "pick-place-truth", "--out", str(tmp_path), "--meshcat", "--set", "t_max=0.3", "--set",
                     "cameras.enabled=false", stdin=subprocess.DEVNULL)  # not a terminal: it does not wait
    assert result.returncode == 1, result.stderr  # 0.3 s: the task cannot end
    assert re.match(r"eyehand: watch the run live at http://localhost:\d+ \(this machine only\)\n$", result.stderr)
    assert (tmp_path / "replay.html").exists()
