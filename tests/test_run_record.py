"""Nothing lost, nothing followed (issue 19, items 1 and 2): twolink replaces only a directory it
provably wrote (its run record, or an old run holding nothing but twolink's files), and
``twolink report`` writes by staging and rename, never through a symbolic link."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from helpers import QUICK_DROP_SPEC, SWEEP_SPEC
from twolink.cli import main
from twolink.experiment import rundir
from twolink.experiment.rundir import OWNER_FILE, RUN_RECORD, OutputDirError, replace_refusal, staging

ROOT = Path(__file__).resolve().parents[1]
#: The quick drop with its report and figures (report.md, configuration.png, frames.png, ...).
DROP_WITH_REPORT = QUICK_DROP_SPEC.replace("report: false", "report: true")


def invoke(*args: object):
    return CliRunner().invoke(main, [str(a) for a in args])


def snapshot(root: Path) -> dict[str, bytes | str]:
    """Every entry below ``root``: a file's bytes, a link's target, a directory as "dir"."""
    out: dict[str, bytes | str] = {}
    for p in sorted(root.rglob("*")):
        rel = str(p.relative_to(root))
        out[rel] = f"-> {os.readlink(p)}" if p.is_symlink() else "dir" if p.is_dir() else p.read_bytes()
    return out


def drop_spec(tmp: Path, text: str = QUICK_DROP_SPEC, name: str = "drop.yaml") -> Path:
    path = tmp / name
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def made(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Run directories made once: "drop" (with its report and figures), "sweep" (points: full)."""
    root = tmp_path_factory.mktemp("made")
    texts = {"drop": DROP_WITH_REPORT,
             "sweep": SWEEP_SPEC.replace("outputs: {recording: false}", "outputs: {recording: false, points: full}")}
    for name, text in texts.items():
        result = invoke("run", drop_spec(root, text, f"{name}.yaml"), "--out", root / name)
        assert result.exit_code == 0, result.output
    return {name: root / name for name in texts}


def copy_of(made: dict[str, Path], name: str, tmp: Path) -> Path:
    """A copy of a run directory made once (the same bytes: its run record holds)."""
    shutil.copytree(made[name], tmp / name, symlinks=True)
    return tmp / name


def refused(result, directory: Path | str, why: str) -> None:
    """Exit 2 and one line naming the directory (no traceback)."""
    assert result.exit_code == 2, result.output
    [line] = result.stderr.splitlines()
    assert line.startswith(f"twolink run: {directory}: ") and why in line, line
    assert "Traceback" not in result.output


# --------------------------------------------------------------------------- data loss


def _project(root: Path) -> Path:
    """A user's project that happens to hold a spec.yaml (an OpenAPI file) and a summary.json."""
    root.mkdir()
    (root / "spec.yaml").write_text("openapi: 3.0.0\ninfo: {title: pets, version: '1'}\n")
    (root / "summary.json").write_text('{"pets": 3}\n')
    (root / "README.md").write_text("my project\n")
    (root / "src").mkdir()
    (root / "src" / "main.py").write_text("print('hello')\n")
    return root


def test_a_project_with_a_spec_yaml_is_refused_and_keeps_every_file(tmp_path: Path) -> None:
    """``twolink run drop.yaml --out /some/project`` used to delete the project (exit 0)."""
    spec = drop_spec(tmp_path)
    project = _project(tmp_path / "project")
    before = snapshot(project)
    refused(invoke("run", spec, "--out", project), project, "its summary.json was not written by twolink")
    (project / "summary.json").unlink()
    before.pop("summary.json")
    refused(invoke("run", spec, "--out", project), project, "is not a twolink run directory (no summary.json)")
    # as the batch would write it: <out-root>/<name>
    os.rename(project, tmp_path / "drop")
    result = invoke("batch", spec, "--out-root", tmp_path)
    assert result.exit_code == 2 and f"{tmp_path / 'drop'}: exists and is not a twolink run directory" in result.stdout
    os.rename(tmp_path / "drop", project)
    assert snapshot(project) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["drop.yaml", "project"]  # no staging left


def test_the_current_directory_and_its_parents_are_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``twolink run spec.yaml --out .`` in a project directory used to delete the project."""
    project = _project(tmp_path / "project")
    (project / "spec.yaml").write_text(QUICK_DROP_SPEC)  # the twolink spec itself is the project's spec.yaml
    before = snapshot(project)
    monkeypatch.chdir(project)
    refused(invoke("run", "spec.yaml", "--out", "."), ".", "is the current directory")
    monkeypatch.chdir(project / "src")
    refused(invoke("run", "../spec.yaml", "--out", ".."), "..", "contains the current directory")
    # even when it is a run directory twolink wrote
    monkeypatch.chdir(tmp_path)
    assert invoke("run", project / "spec.yaml", "--out", tmp_path / "run").exit_code == 0
    run_before = snapshot(tmp_path / "run")
    monkeypatch.chdir(tmp_path / "run")
    refused(invoke("run", project / "spec.yaml", "--out", "."), ".", "is the current directory")
    assert snapshot(tmp_path / "run") == run_before and snapshot(project) == before


def test_a_home_directory_a_file_and_links_to_them_are_refused(tmp_path: Path) -> None:
    spec = drop_spec(tmp_path)
    home = tmp_path / "home"
    (home / ".ssh").mkdir(parents=True)
    (home / ".ssh" / "config").write_text("Host *\n")
    (home / ".bashrc").write_text("export A=1\n")
    (home / "spec.yaml").write_text(QUICK_DROP_SPEC)
    before = snapshot(home)
    refused(invoke("run", spec, "--out", home), home, "no summary.json")
    link = tmp_path / "to-home"
    link.symlink_to(home, target_is_directory=True)
    refused(invoke("run", spec, "--out", link), link, "no summary.json")
    assert snapshot(home) == before and link.is_symlink()
    afile = tmp_path / "afile"
    afile.write_text("keep")
    assert invoke("run", spec, "--out", afile).exit_code == 2  # click: "... is a file"
    with pytest.raises(OutputDirError, match="exists and is not a directory"):
        with staging(afile):
            raise AssertionError("must not start")
    assert afile.read_text() == "keep"


def test_a_run_directory_with_a_link_inside_or_a_forged_record_is_refused(tmp_path: Path) -> None:
    spec = drop_spec(tmp_path)
    out = tmp_path / "run"
    assert invoke("run", spec, "--out", out).exit_code == 0
    assert replace_refusal(out) is None  # twolink's, as written
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "data").write_text("keep")
    (out / "elsewhere").symlink_to(victim)
    refused(invoke("run", spec, "--out", out), out, "holds elsewhere, a symbolic link twolink did not write")
    (out / "elsewhere").unlink()
    record = json.loads((out / RUN_RECORD).read_text())
    (out / RUN_RECORD).write_text(json.dumps({**record, "program": "not-twolink"}))
    refused(invoke("run", spec, "--out", out), out, f"its {RUN_RECORD} is not a twolink run record")
    (out / RUN_RECORD).write_text(json.dumps(record))
    assert invoke("run", spec, "--out", out).exit_code == 0 and (victim / "data").read_text() == "keep"


def test_a_sweeps_points_have_run_records_and_the_parent_lists_them(tmp_path: Path) -> None:
    spec = drop_spec(tmp_path, SWEEP_SPEC)
    out = tmp_path / "sweep"
    assert invoke("run", spec, "--out", out).exit_code == 0
    for point in ("0-2", "1-4"):  # each point a run directory of its own
        assert replace_refusal(out / "points" / point) is None
        assert json.loads((out / "points" / point / RUN_RECORD).read_text())["program"] == "twolink"
    record = json.loads((out / RUN_RECORD).read_text())
    assert {"points/0-2/.twolink-run.json", "points/0-2/summary.json", "sweep.json"} <= set(record["files"])
    (out / "points" / "1-4" / "mine.csv").write_text("1,2\n")
    refused(invoke("run", spec, "--out", out), out, "holds points/1-4/mine.csv, a file twolink did not write")
    assert (out / "points" / "1-4" / "mine.csv").read_text() == "1,2\n"


# --------------------------------------------------------------------------- runs made before run records


def test_the_committed_reports_are_run_directories_twolink_may_replace() -> None:
    """``twolink batch experiments/ --out-root reports`` rewrites them (with or without records)."""
    reports = sorted(p for p in (ROOT / "reports").iterdir() if p.is_dir())
    assert reports
    assert {p.name: replace_refusal(p) for p in reports} == {p.name: None for p in reports}


def test_a_run_without_a_record_is_replaced_only_when_it_holds_nothing_but_twolinks_files(tmp_path: Path) -> None:
    spec = drop_spec(tmp_path, SWEEP_SPEC)
    out = tmp_path / "sweep"
    assert invoke("run", spec, "--out", out).exit_code == 0
    for record in out.rglob(RUN_RECORD):  # as an earlier twolink left it
        record.unlink()
    assert replace_refusal(out) is None
    (out / "points" / "0-2" / "notes.md").write_text("mine")
    assert replace_refusal(out) == f"holds points/0-2/notes.md, a file twolink did not write (no {RUN_RECORD})"
    (out / "points" / "0-2" / "notes.md").unlink()
    (out / "thesis.tex").write_text("mine")
    refused(invoke("run", spec, "--out", out), out, "holds thesis.tex, a file twolink did not write")
    (out / "thesis.tex").unlink()
    assert invoke("run", spec, "--out", out).exit_code == 0 and (out / RUN_RECORD).is_file()


def test_a_directory_without_a_record_whose_summary_is_not_of_its_spec_is_refused(tmp_path: Path) -> None:
    """A user's directory with a summary.json shaped like twolink's, any spec.yaml and their own report.md."""
    spec = drop_spec(tmp_path, DROP_WITH_REPORT)
    out = tmp_path / "drop"
    assert invoke("run", spec, "--out", out).exit_code == 0
    (out / RUN_RECORD).unlink()  # as an earlier twolink left it
    assert replace_refusal(out) is None
    summary = json.loads((out / "summary.json").read_text())
    (out / "summary.json").write_text(json.dumps({**summary, "spec_hash": "0" * 64}))
    why = "is not a twolink run directory (its summary.json's spec_hash is not that of the spec.yaml beside it)"
    assert replace_refusal(out) == why
    (out / "summary.json").write_text(json.dumps(summary))
    (out / "spec.yaml").write_text("openapi: 3.0.0\n")
    assert replace_refusal(out) == why


# --------------------------------------------------------------------------- directories that cannot be written


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a directory without write permission")
def test_an_empty_directory_without_write_permission_is_exit_2(tmp_path: Path) -> None:
    spec = drop_spec(tmp_path)
    out = tmp_path / "locked"
    out.mkdir(mode=0o555)
    try:
        refused(invoke("run", spec, "--out", out), out, "cannot be written (permission denied)")
    finally:
        os.chmod(out, 0o755)
    assert list(out.iterdir()) == [] and sorted(p.name for p in tmp_path.iterdir()) == ["drop.yaml", "locked"]


def test_an_unwritable_directory_is_exit_2_as_a_user_without_root_sees_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
) -> None:
    """As root (these tests' usual user) permissions do not bite: the calls that fail for a user
    without root are made to fail as they would, EACCES, checked up front and at the swap."""
    spec = drop_spec(tmp_path)
    out = tmp_path / "locked"
    out.mkdir()
    real_access = os.access

    def access(path: object, mode: int, **kw: object) -> bool:  # no write permission on ``out``
        return not (Path(path) == out and mode & os.W_OK) and real_access(path, mode, **kw)

    monkeypatch.setattr(rundir.os, "access", access)
    refused(invoke("run", spec, "--out", out), out, "cannot be written (permission denied)")
    monkeypatch.undo()
    real_write_owner = rundir._write_owner

    def write_owner(directory: Path) -> None:  # writing into ``out`` is what fails without permission
        if directory == out:
            raise PermissionError(13, "Permission denied", str(directory / OWNER_FILE))
        real_write_owner(directory)

    monkeypatch.setattr(rundir, "_write_owner", write_owner)
    refused(invoke("run", spec, "--out", out), out, "cannot be replaced: Permission denied")
    assert list(out.iterdir()) == [] and sorted(p.name for p in tmp_path.iterdir()) == ["drop.yaml", "locked"]


# --------------------------------------------------------------------------- twolink report and links


def test_report_replaces_a_linked_report_and_figure_and_leaves_their_targets(tmp_path: Path, made) -> None:
    """``twolink report`` used to write report.md (whose lines the spec's description controls)
    and the figures through links planted in the run directory."""
    out = copy_of(made, "drop", tmp_path)
    report, figure = (out / "report.md").read_bytes(), (out / "frames.png").read_bytes()
    victims = tmp_path / "victims"
    victims.mkdir()
    for name in ("report.md", "frames.png"):
        (victims / name).write_text(f"the user's {name}\n")
        (out / name).unlink()
        (out / name).symlink_to(victims / name)
    result = invoke("report", out)
    assert result.exit_code == 0, result.output
    assert {p.name: p.read_text() for p in victims.iterdir()} == {
        "report.md": "the user's report.md\n", "frames.png": "the user's frames.png\n"}
    assert not (out / "report.md").is_symlink() and (out / "report.md").read_bytes() == report
    assert not (out / "frames.png").is_symlink() and (out / "frames.png").read_bytes() == figure
    assert replace_refusal(out) is None  # the run record was kept up to date: still twolink's to replace
    assert not [p for p in out.iterdir() if p.name.startswith(".twolink-files")]  # no staging left


def test_report_never_writes_through_a_linked_run_record(tmp_path: Path, made) -> None:
    out = copy_of(made, "drop", tmp_path)
    victim = tmp_path / "victim.json"
    shutil.copy(out / RUN_RECORD, victim)
    before = victim.read_bytes()
    (out / RUN_RECORD).unlink()
    (out / RUN_RECORD).symlink_to(victim)
    assert invoke("report", out).exit_code == 0
    assert victim.read_bytes() == before and (out / RUN_RECORD).is_symlink()
    assert replace_refusal(out) == f"is not a twolink run directory (its {RUN_RECORD} is not a twolink run record)"


def test_report_keeps_the_records_of_a_sweep_and_its_points_up_to_date(tmp_path: Path, made) -> None:
    """A point's report rewritten with other bytes (as by another version): both records follow."""
    out = copy_of(made, "sweep", tmp_path)
    point = out / "points" / "0-2"
    report = (point / "report.md").read_bytes()
    (point / "report.md").write_text("an older twolink's report\n")
    assert rundir.update_run_record(point, ["report.md"])
    assert rundir.update_run_record(out, ["points/0-2/report.md", f"points/0-2/{RUN_RECORD}"])
    assert replace_refusal(out) is None
    assert invoke("report", out).exit_code == 0
    assert (point / "report.md").read_bytes() == report
    assert replace_refusal(point) is None and replace_refusal(out) is None


@pytest.mark.parametrize("linked", ["points/0-2", "points"])
def test_report_refuses_a_child_run_reached_through_a_link(tmp_path: Path, made, linked: str) -> None:
    out = copy_of(made, "sweep", tmp_path)
    elsewhere = tmp_path / "elsewhere"
    shutil.move(out / linked, elsewhere)
    (out / linked).symlink_to(elsewhere, target_is_directory=True)
    before = snapshot(elsewhere)
    result = invoke("report", out)
    assert result.exit_code == 2, result.output
    # The sweep's saved entries are checked first (rundir.child_run_dir); the runner checks again
    # whatever a kind's child_runs returns (runner._child_inside).
    [line] = result.stderr.splitlines()
    assert line.startswith(f"{out / 'sweep.json'}: child run directory ") and f"symbolic link {out / linked};" in line
    assert snapshot(elsewhere) == before


def test_a_killed_reports_staging_is_twolinks_and_the_next_report_removes_it(tmp_path: Path, made) -> None:
    import subprocess
    import sys

    out = copy_of(made, "drop", tmp_path)
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    left = out / ".twolink-files.tmp-abcd1234"  # what a SIGKILL during `twolink report` leaves
    left.mkdir()
    (left / OWNER_FILE).write_text(json.dumps({"program": "twolink", "pid": proc.pid, "start": None,
                                               "boot_id": None, "host": os.uname().nodename}))
    (left / "report.md").write_text("half")
    assert replace_refusal(out) is None
    assert invoke("report", out).exit_code == 0 and not left.exists()
    alive = out / ".twolink-files.tmp-live"  # one whose process still runs is not
    alive.mkdir()
    (alive / OWNER_FILE).write_text(json.dumps({"program": "twolink", "pid": os.getpid(), "start": None,
                                                "boot_id": None, "host": os.uname().nodename}))
    assert replace_refusal(out).startswith("holds .twolink-files.tmp-live, a directory twolink did not write")


def test_a_failed_report_of_a_sweep_still_records_its_rewritten_points(tmp_path: Path, made, monkeypatch) -> None:
    """The points' reports are rewritten first; the sweep's own report failing afterwards must
    not leave its record listing the points' old bytes (it would be refused for ever)."""
    from twolink.experiment import runner

    out = copy_of(made, "sweep", tmp_path)
    point = out / "points" / "0-2"
    (point / "report.md").write_text("an older twolink's report\n")
    assert rundir.update_run_record(point, ["report.md"])
    assert rundir.update_run_record(out, ["points/0-2/report.md", f"points/0-2/{RUN_RECORD}"])
    real = runner._write_report

    def write_report(kind, dest, *args):
        if Path(dest).parent == out:  # the sweep's own staging directory
            raise RuntimeError("the sweep's figure failed")
        real(kind, dest, *args)

    monkeypatch.setattr(runner, "_write_report", write_report)
    result = invoke("report", out)
    assert result.exit_code == 1 and "RuntimeError: the sweep's figure failed" in result.output, result.output
    assert (point / "report.md").read_text() != "an older twolink's report\n"  # the point was rewritten
    assert replace_refusal(point) is None and replace_refusal(out) is None


def test_only_twolinks_own_bookkeeping_is_passed_over(tmp_path: Path, made) -> None:
    """A file at the owner record's or run record's name that is not one, and a record listing
    paths outside the run, make the directory a user's."""
    out = copy_of(made, "drop", tmp_path)
    (out / OWNER_FILE).write_text("my precious notes")
    assert replace_refusal(out) == (f"holds {OWNER_FILE}, a file twolink did not write "
                                    f"({RUN_RECORD} does not list it)")
    (out / OWNER_FILE).unlink()
    record = json.loads((out / RUN_RECORD).read_text())
    for name in ("../victim.txt", "/etc/passwd", "report.md/../report.md", "a\\b"):
        (out / RUN_RECORD).write_text(json.dumps({**record, "files": {**record["files"], name: "0"}}))
        assert replace_refusal(out) == f"is not a twolink run directory (its {RUN_RECORD} is not a twolink run record)"
    lone = tmp_path / "lone"
    lone.mkdir()
    (lone / RUN_RECORD).write_text("my notes, under an unlucky name")
    assert replace_refusal(lone) is not None  # not an empty directory


@pytest.mark.parametrize("name", ["a.tmp-b", "a.old-12345678"])
def test_an_out_named_like_a_staging_sibling_is_refused(tmp_path: Path, name: str) -> None:
    """``a.tmp-b`` would be taken for a staging directory of ``a`` (and removed by its runs)."""
    spec = drop_spec(tmp_path)
    out = tmp_path / name
    refused(invoke("run", spec, "--out", out), out, "which twolink keeps for the temporary directories")
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["drop.yaml"]
    link = tmp_path / "latest"
    (tmp_path / name).mkdir()
    link.symlink_to(tmp_path / name)
    refused(invoke("run", spec, "--out", link), link, "which twolink keeps for the temporary directories")
    assert list((tmp_path / name).iterdir()) == []
