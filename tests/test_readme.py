"""Every command and example the README prints succeeds as printed (issue 8, item 8).

The README's ``sh`` code blocks are parsed for ``twolink ...`` commands (a recipe that needs
something the README cannot provide, such as a Dask cluster, goes in a ``text`` block) (also inside the two
``... && .venv/bin/twolink ...`` lines); each runs, in README order, through click's runner in
a temporary copy of the repository's ``experiments/`` and ``reports/``, and must exit 0. Then
the ``python`` examples run there, and the ``yaml`` spec example validates. The committed
``reports/`` must come out unchanged and nothing may be written outside ``runs/``: what keeps
``git status`` clean after the README's two commands.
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


def _snapshot(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def test_the_readme_has_the_commands_it_documents() -> None:
    commands = readme_commands()
    assert ["run", "experiments/hop.yaml"] == commands[0]  # the main command
    assert ["batch", "experiments/", "--jobs", "2", "--compare", "reports/"] == commands[1]  # the test command
    assert any(c[:3] == ["-v", "run", "experiments/hop.yaml"] and "robot.m1=3" in c for c in commands)
    assert {c[0] if c[0] != "-v" else c[1] for c in commands} >= {"validate", "show", "run", "report", "batch"}


def test_every_readme_command_and_example_succeeds(tmp_path: Path) -> None:
    for name in ("experiments", "reports"):
        shutil.copytree(ROOT / name, tmp_path / name)
    before = _snapshot(tmp_path)
    runner = CliRunner()
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        for args in readme_commands():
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
    after = _snapshot(tmp_path)
    assert {k: v for k, v in after.items() if not k.startswith("runs" + os.sep)} == before
    assert (tmp_path / "runs" / "hop" / "report.md").is_file()


@pytest.mark.parametrize("lang", ["sh", "python", "yaml"])
def test_the_readme_has_examples_of_each_kind(lang: str) -> None:
    assert any(b[0] == lang for b in BLOCKS)
