"""Output folders and files (issue 28, item 1): a folder someone else filled is refused (one line,
exit 2, nothing touched) unless --force, and --force deletes nothing; output files replace only
regular files; a folder being written is locked against a second writer."""

from __future__ import annotations

import os

import pytest

from hopftrack.errors import UsageError
from hopftrack.outdir import MARKER, FolderLock, check_owned, claim, read_marker, take
from test_reliability import one_line

TINY_TRAIN = ["--steps", "128", "--env.num_envs", "16", "--ppo.num_steps_per_env", "8", "--ppo.num_mini_batches", "2",
              "--policy.hidden_dims", "16", "--runner.torch_threads", "1", "--env.physics.nthread", "1"]


@pytest.fixture
def foreign(tmp_path):
    """A folder of someone else's files, among them names hopftrack writes."""
    d = tmp_path / "mine"
    (d / "src").mkdir(parents=True)
    for name in ("config.json", "history.json", "eval.json", "summary.json", "sweep.json", "controller.json"):
        (d / name).write_text("keep")
    (d / "src" / "main.c").write_text("int main;")
    return d


def snapshot(folder):
    return {os.path.relpath(os.path.join(r, f), folder): open(os.path.join(r, f), "rb").read()
            for r, _, fs in os.walk(folder) for f in fs}


@pytest.mark.parametrize("args", [
    ("train", "--out", "DIR", *TINY_TRAIN),
    ("train", "--out", "DIR", "--resume"),
    ("demo", "--out", "DIR", "--seconds-per-step", "0.1", "--eval-seconds", "0.1"),
    ("export", "--out", "DIR"),
    ("sweep", "--out", "DIR", "--trials", "1", "--seeds", "1"),
    ("ablate", "--out", "DIR", "--seeds", "1"),
    ("ablate", "--out", "OTHER", "--report-dir", "DIR", "--seeds", "1"),
    ("recipe", "go1_range", "--out", "DIR"),
])
def test_a_folder_of_someone_elses_files_is_refused_untouched(args, foreign, cli, tmp_path):
    before = snapshot(foreign)
    args = [str(foreign) if a == "DIR" else str(tmp_path / "other") if a == "OTHER" else a for a in args]
    line = one_line(cli(*args))
    assert "--force" in line or "checkpoint" in line, line
    assert snapshot(foreign) == before and sorted(os.listdir(foreign)) == sorted(before_names(before))
    assert not (tmp_path / "other").exists()


def before_names(snap):
    return {p.split(os.sep)[0] for p in snap}


def test_the_marker_says_who_wrote_a_folder_and_kinds_do_not_mix(tmp_path):
    d = tmp_path / "run"
    take(str(d), "train", {"a": 1}).release()
    mark = read_marker(str(d))
    assert mark["kind"] == "train" and mark["config_hash"] and "command" in mark
    (d / "history.json").write_text("[]")
    check_owned(str(d), "train")  # ours: fine
    with pytest.raises(UsageError, match="train folder, not a demo"):
        check_owned(str(d), "demo")
    check_owned(str(d), "demo", force=True)


def test_force_writes_into_a_foreign_folder_and_deletes_nothing(foreign, cli):
    before = snapshot(foreign)
    r = cli("train", "--out", foreign, "--force", *TINY_TRAIN)
    assert r.returncode == 0, r.stderr
    after = snapshot(foreign)
    assert after["src/main.c"] == b"int main;"  # nothing of theirs deleted
    assert all(p in after for p in before)
    assert read_marker(str(foreign))["kind"] == "train"  # the marker is written then


def test_a_second_writer_of_a_folder_gets_one_line(tmp_path, cli):
    run = tmp_path / "run"
    lock = take(str(run), "train")
    try:
        line = one_line(cli("train", "--out", run, *TINY_TRAIN))
        assert "being written by another hopftrack process" in line and str(os.getpid()) in line
        with pytest.raises(UsageError):
            FolderLock(str(run))
    finally:
        lock.release()
    FolderLock(str(run)).release()  # free again once released


@pytest.mark.parametrize("kind", ["symlink", "device", "folder"])
def test_output_files_replace_only_regular_files(kind, tmp_path, cli, tiny_policy):
    target = tmp_path / "keep.json"
    target.write_text("keep")
    out = tmp_path / "out.json"
    if kind == "symlink":
        out.symlink_to(target)
    elif kind == "folder":
        out.mkdir()
    else:
        out = "/dev/null"
    line = one_line(cli("eval", "--policy", tiny_policy, "--seconds", "0.1", "--speeds", "0.4", "--json", out))
    assert str(out) in line
    assert target.read_text() == "keep"
    if kind == "symlink":
        assert os.path.islink(out)
    if kind == "device":
        assert os.path.exists("/dev/null") and not os.path.isfile("/dev/null")


def test_atomic_writer_refuses_a_symlink_at_write_time(tmp_path):
    from hopftrack.files import atomic_write_text

    (tmp_path / "t").write_text("keep")
    (tmp_path / "l").symlink_to(tmp_path / "t")
    with pytest.raises(UsageError, match="symlink"):
        atomic_write_text(str(tmp_path / "l"), "new")
    assert (tmp_path / "t").read_text() == "keep" and os.path.islink(tmp_path / "l")


@pytest.mark.parametrize("flag", ["--json", "--markdown", "--plot"])
def test_an_empty_output_name_is_refused_not_ignored(flag, cli, no_work_eval):
    extra = ["--suite", "range"] if flag == "--plot" else []
    assert "give a file name" in one_line(cli("eval", flag, "", *extra))


@pytest.fixture
def no_work_eval(monkeypatch):
    def boom(*a, **k):
        raise AssertionError("the work started")

    monkeypatch.setattr("hopftrack.learn.policy.load_policy", boom)


def test_claim_keeps_an_existing_marker(tmp_path):
    d = tmp_path / "x"
    d.mkdir()
    claim(str(d), "demo", {"a": 1})
    first = (d / MARKER).read_text()
    claim(str(d), "demo", {"a": 2})
    assert (d / MARKER).read_text() == first
