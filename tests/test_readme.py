"""Every command and example the README prints succeeds as printed (issue 8, item 8).

The README's ``sh`` code blocks are parsed for ``twolink ...`` commands (a recipe that needs
something the README cannot provide, such as a Dask cluster, goes in a ``text`` block) (also inside the two
``... && .venv/bin/twolink ...`` lines); each runs, in README order, through click's runner in
a temporary copy of the repository's ``experiments/`` and ``reports/``, and must exit 0. Then
the ``python`` examples run there, and the ``yaml`` spec example validates. The committed
``reports/`` must come out unchanged and nothing may be written outside ``runs/``: what keeps
``git status`` clean after the README's two commands.

One command is not run here: the last step of the README's test command (the line after
``<!-- ci:test-command -->``), ``twolink batch experiments/ --jobs 2 --compare reports/``. That
command is ``pytest && ... && twolink batch ...``: whoever runs it (``.ci/run`` does, verbatim)
runs the batch right after this suite, and its exit status is the command's. Running it here
too ran every experiment twice in CI (30-60 s) and checked nothing more. What the batch needs
is still checked here: every spec of ``experiments/`` validates (``twolink validate
experiments/``), and ``batch ... --compare reports/`` runs on two of them.
"""

from __future__ import annotations

import hashlib
import os
import re
import shlex
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from twolink.cli import main

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
BLOCKS = re.findall(r"^```(\w*)\n(.*?)^```", README, flags=re.S | re.M)


def readme_commands() -> list[list[str]]:
    """The argument lists of every ``twolink`` command in the README's sh blocks, in order."""
    commands = []
    for lang, body in BLOCKS:
        if lang != "sh":
            continue
        for line in body.splitlines():
            for part in line.split("&&"):
                words = shlex.split(part.split("#", 1)[0])
                if words and Path(words[0]).name == "twolink":
                    commands.append(words[1:])
    return commands


def ci_test_command() -> str:
    """The README's test command: the line after ``<!-- ci:test-command -->`` and its sh fence."""
    lines = README.splitlines()
    i = lines.index("<!-- ci:test-command -->")
    assert lines[i + 1] == "```sh", "the test command must be the first line of the sh block after the marker"
    return lines[i + 2]


def ci_batch() -> list[str]:
    """The twolink arguments of the test command's last step (run by whoever runs the test command)."""
    words = shlex.split(ci_test_command().split("&&")[-1])
    assert Path(words[0]).name == "twolink", "the test command's last step must be its twolink batch"
    return words[1:]


def _snapshot(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def test_the_readme_has_the_commands_it_documents() -> None:
    commands = readme_commands()
    assert ["run", "experiments/hop.yaml"] == commands[0]  # the main command
    assert ["batch", "experiments/", "--jobs", "2", "--compare", "reports/"] == commands[1]  # the test command
    assert any(c[:3] == ["-v", "run", "experiments/hop.yaml"] and "robot.m1=3" in c for c in commands)
    assert {c[0] if c[0] != "-v" else c[1] for c in commands} >= {"validate", "show", "run", "report", "batch"}


@pytest.mark.timeout(300)  # it runs every README command, the 3645-point hop-map among them (about 90 s with a cold point cache)
def test_every_readme_command_and_example_succeeds(tmp_path: Path) -> None:
    for name in ("experiments", "reports"):
        shutil.copytree(ROOT / name, tmp_path / name)
    before = _snapshot(tmp_path)
    runner = CliRunner()
    cwd = os.getcwd()
    os.chdir(tmp_path)
    skipped = ci_batch()  # runs right after this suite, as the test command's last step (module docstring)
    try:
        for args in readme_commands():
            if args == skipped:
                skipped = None  # only its one place in the test command; the same text elsewhere would run
                continue
            result = runner.invoke(main, args)
            assert result.exit_code == 0, f"twolink {' '.join(args)} exited {result.exit_code}:\n{result.output}"
            assert "Traceback" not in result.output
        for lang, body in BLOCKS:
            if lang == "python":
                exec(compile(body, "README.md", "exec"), {})  # noqa: S102 - the README's own example
            elif lang == "yaml":
                Path("example.yaml").write_text(body, encoding="utf-8")
                result = runner.invoke(main, ["validate", "example.yaml"])
                assert result.exit_code == 0, result.output
                os.remove("example.yaml")
    finally:
        os.chdir(cwd)
    assert skipped is None, "the test command's batch is not among the README's commands"
    after = _snapshot(tmp_path)
    assert {k: v for k, v in after.items() if not k.startswith("runs" + os.sep)} == before
    assert (tmp_path / "runs" / "hop" / "report.md").is_file()


def test_the_command_not_run_here_is_the_one_ci_runs_after_the_suite() -> None:
    """The skip is honest only while the skipped batch is the test command's last step, after its
    pytest, and ``.ci/run`` runs that line as it is."""
    steps = [part.strip() for part in ci_test_command().split("&&")]
    pytest_step = next(i for i, part in enumerate(steps) if " -m pytest" in part)
    assert pytest_step < len(steps) - 1 and ci_batch() == ["batch", "experiments/", "--jobs", "2", "--compare", "reports/"]
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert "<!-- ci:test-command -->" in ci and 'bash -euo pipefail -c "$cmd"' in ci
    # and what the batch needs holds: the README validates experiments/ and runs batch --compare
    commands = readme_commands()
    assert ["validate", "experiments/"] in commands
    assert any(c[0] == "batch" and "--compare" in c and c != ci_batch() for c in commands)


@pytest.mark.parametrize("lang", ["sh", "python", "yaml"])
def test_the_readme_has_examples_of_each_kind(lang: str) -> None:
    assert any(b[0] == lang for b in BLOCKS)
