"""perigon.fileio: outputs appear whole or not at all, honour the umask, are locked while written;
inputs that are not regular files are refused at once."""
from __future__ import annotations

import os
import signal
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from perigon import fileio
from perigon.errors import InputError, OutputError


@pytest.fixture()
def umask():
    """Set the process umask for one test (restored afterwards)."""
    old = os.umask(0o022)
    os.umask(old)

    def set_(mask: int) -> None:
        os.umask(mask)

    yield set_
    os.umask(old)


def mode(p: Path) -> int:
    return stat.S_IMODE(p.stat().st_mode)


@pytest.mark.parametrize("mask", [0o022, 0o077, 0o002])
def test_atomic_files_get_the_mode_the_umask_gives_not_0600(tmp_path, umask, mask):
    umask(mask)
    assert fileio.current_umask() == mask
    target = tmp_path / "model.toml"
    fileio.atomic_write_text(target, "new")
    assert mode(target) == 0o666 & ~mask
    target.chmod(0o640)                       # a file the user restricted keeps its mode when replaced
    fileio.atomic_write_text(target, "newer")
    assert mode(target) == 0o640 and target.read_text() == "newer"


@pytest.mark.parametrize("mask", [0o022, 0o077])
def test_a_staged_folder_appears_in_one_rename_with_umask_modes(tmp_path, umask, mask):
    umask(mask)
    out = tmp_path / "session"
    with fileio.staged_folder(out, last=["b.txt"]) as st:
        st.write("a.txt", "a")
        st.write("b.txt", b"b")
        assert not out.exists()               # nothing visible until the end
    assert sorted(p.name for p in out.iterdir()) == ["a.txt", "b.txt"]
    assert mode(out) == 0o777 & ~mask
    assert mode(out / "a.txt") == 0o666 & ~mask
    assert [p.name for p in tmp_path.iterdir()] == ["session"]


def test_a_staged_folder_interrupted_leaves_the_old_folder_and_no_stage(tmp_path):
    new, old = tmp_path / "new", tmp_path / "old"
    old.mkdir()
    (old / "a.txt").write_text("old a")
    for out in (new, old):
        with pytest.raises(KeyboardInterrupt):
            with fileio.staged_folder(out) as st:
                st.write("a.txt", "new a")
                raise KeyboardInterrupt
    assert not new.exists()
    assert [p.name for p in old.iterdir()] == ["a.txt"] and (old / "a.txt").read_text() == "old a"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old"]
    assert fileio.remove_temporaries() == []


def test_an_oserror_while_writing_is_an_output_error_and_leaves_no_temporary(tmp_path, monkeypatch):
    target = tmp_path / "model.toml"
    target.write_text("old")

    def full(_fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(fileio.os, "fsync", full)
    with pytest.raises(OutputError, match=r"cannot write .*model.toml: No space left on device"):
        fileio.atomic_write_text(target, "new")
    assert target.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["model.toml"]


def test_sigterm_inside_a_deferred_section_is_delivered_after_it(tmp_path):
    previous = signal.signal(signal.SIGTERM, fileio.raise_terminated)
    done = []
    try:
        with pytest.raises(fileio.Terminated) as info:
            with fileio.signals_deferred():
                signal.raise_signal(signal.SIGTERM)
                done.append("the section went on to its end")
        assert done and info.value.signum == signal.SIGTERM
        assert isinstance(info.value, KeyboardInterrupt)       # every Ctrl-C clean-up applies to it
    finally:
        signal.signal(signal.SIGTERM, previous)


HOLDER = textwrap.dedent("""
    import sys
    from perigon.fileio import lock_output
    lock = lock_output(sys.argv[1])
    print("locked", flush=True)
    sys.stdin.read()          # hold the lock until the test closes stdin
    lock.release()
""")


def test_a_second_process_cannot_take_the_lock_until_the_first_releases_it(tmp_path):
    out = tmp_path / "session"
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, str(out)], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(InputError, match=rf"session: another perigon process \(pid {holder.pid}\) is writing"):
            fileio.lock_output(out)
    finally:
        holder.stdin.close()
        holder.wait(timeout=30)
    lock = fileio.lock_output(out)          # free again
    lock.release()
    assert list(tmp_path.iterdir()) == []   # the lock file is gone with the lock


def test_two_names_of_one_output_share_one_lock(tmp_path, monkeypatch):
    real = tmp_path / "real"
    real.mkdir()
    (tmp_path / "link").symlink_to(real)
    lock = fileio.lock_output(tmp_path / "link" / "model.toml")
    try:
        with pytest.raises(InputError, match="another perigon process"):
            fileio.lock_output(real / "model.toml")
        monkeypatch.chdir(real)
        with pytest.raises(InputError, match="another perigon process"):
            fileio.lock_output("model.toml")
    finally:
        lock.release()


def test_the_lock_makes_missing_parent_folders_and_removes_them_if_nothing_was_written(tmp_path):
    out = tmp_path / "a" / "b" / "model.toml"
    lock = fileio.lock_output(out)
    assert out.parent.is_dir()
    lock.release()
    assert list(tmp_path.iterdir()) == []


def test_a_fifo_given_as_an_input_is_refused_at_once(tmp_path):
    fifo = tmp_path / "points.csv"
    os.mkfifo(fifo)
    with pytest.raises(InputError, match=r"points.csv: is a FIFO \(named pipe\), not a regular file"):
        fileio.read_input_text(fifo, "a CSV file")
    with pytest.raises(InputError, match="is a directory"):
        fileio.read_input_text(tmp_path, "a CSV file")


def test_a_run_stops_only_the_child_processes_it_started(tmp_path):
    """main() in a program that has its own worker processes leaves them alone."""
    import multiprocessing
    import time

    from perigon.cli import main

    ctx = multiprocessing.get_context("fork")
    mine = ctx.Process(target=time.sleep, args=(30,))
    mine.start()
    try:
        assert main(["robots"]) == 0
        assert mine.is_alive()
    finally:
        mine.terminate()
        mine.join(5)
