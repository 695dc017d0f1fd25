"""Outputs are created exclusively: no symlink followed, no spool wiped, no FIFO opened."""

from __future__ import annotations

import os

import can
import pytest

from hil.errors import RecordingError, UsageError
from hil.outputs import check_output_dir, check_output_file, create_exclusive
from hil.recording.buslog import BusLogger, read_spool


def test_a_symlink_is_never_followed(tmp_path):
    target = tmp_path / "precious"
    target.write_text("keep me")
    link = tmp_path / "out.bin"
    link.symlink_to(target)
    with pytest.raises(FileExistsError):
        create_exclusive(link)
    fd = create_exclusive(link, force=True)     # replaces the link, not what it points to
    os.write(fd, b"new")
    os.close(fd)
    assert target.read_text() == "keep me"
    assert not link.is_symlink() and link.read_bytes() == b"new"
    dangling = tmp_path / "dangling"
    dangling.symlink_to(tmp_path / "nowhere")
    with pytest.raises(FileExistsError):
        create_exclusive(dangling)
    assert not (tmp_path / "nowhere").exists()


def test_a_fifo_is_refused_without_opening_it(tmp_path):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with pytest.raises(UsageError, match="fifo exists and is not a regular file"):
        create_exclusive(fifo, force=True)          # would block forever if opened
    with pytest.raises(UsageError, match="fifo is a FIFO; give the path of a file"):
        check_output_file(fifo)


@pytest.mark.parametrize(("path", "match"), [
    ("/proc/x.mcap", "is under /proc, a kernel pseudo file system"),
    ("/dev/full", "is under /dev, a kernel pseudo file system"),
    ("{tmp}/missing/x.mcap", "directory {tmp}/missing does not exist"),
    ("{tmp}/file/x.mcap", "a part of the path is a file, not a directory"),
    ("{tmp}", "is a directory; give the path of a file"),
])
def test_unwritable_output_files(tmp_path, path, match):
    (tmp_path / "file").write_text("")
    with pytest.raises(UsageError, match=match.format(tmp=tmp_path)):
        check_output_file(path.format(tmp=tmp_path))


def test_output_dirs(tmp_path):
    (tmp_path / "file").write_text("")
    assert check_output_dir(tmp_path / "new" / "deeper") == tmp_path / "new" / "deeper"
    with pytest.raises(UsageError, match="file/sub: a part of the path is a file"):
        check_output_dir(tmp_path / "file" / "sub")
    with pytest.raises(UsageError, match="under /sys"):
        check_output_dir("/sys/kernel/x")


def test_a_read_only_directory(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    if os.geteuid() == 0:   # root writes into a mode-0500 directory: mount a read-only fs
        import subprocess

        if subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=16k", "tmpfs", str(ro)],
                          capture_output=True).returncode != 0:
            pytest.skip("root, and cannot mount a read-only tmpfs here")
        try:
            with pytest.raises(UsageError, match="cannot create files in .*Read-only file system"):
                check_output_dir(ro)
            with pytest.raises(UsageError, match="cannot create files in .*Read-only file system"):
                check_output_file(ro / "x.mcap")
        finally:
            subprocess.run(["umount", str(ro)], check=False)
        return
    os.chmod(ro, 0o500)
    try:
        with pytest.raises(UsageError, match="cannot create files in"):
            check_output_dir(ro)
    finally:
        os.chmod(ro, 0o700)


def _frame(i: int) -> can.Message:
    return can.Message(arbitration_id=0x61, data=bytes([i, 1, 2]), is_extended_id=False,
                       timestamp=1.0 + i)


def test_an_existing_spool_is_never_wiped(tmp_path):
    log = tmp_path / "bus.asc"
    first = BusLogger(log, buffer_frames=2)
    for i in range(4):
        first.log(_frame(i), rx=False)        # two full buffers reach the spool
    os.close(first._fd)                       # the process "dies" here: no close()
    spool = log.with_name("bus.asc.spool")
    before = spool.read_bytes()
    assert len(read_spool(spool)) == 4
    for force in (False, True):
        with pytest.raises(RecordingError, match="bus.asc.spool exists: the raw frames of an "
                                                 "earlier run that did not finish"):
            BusLogger(log, force=force)
    assert spool.read_bytes() == before


def test_a_symlinked_spool_is_refused(tmp_path):
    target = tmp_path / "precious"
    target.write_text("keep me")
    log = tmp_path / "bus.blf"
    log.with_name("bus.blf.spool").symlink_to(target)
    with pytest.raises(RecordingError, match="spool exists"):
        BusLogger(log)
    assert target.read_text() == "keep me"


def test_the_log_itself_replaces_a_symlink_only_with_force(tmp_path):
    target = tmp_path / "precious"
    target.write_text("keep me")
    log = tmp_path / "bus.asc"
    log.symlink_to(target)
    with pytest.raises(RecordingError, match="already exists"):
        BusLogger(log)
    with BusLogger(log, force=True) as bl:
        bl.log(_frame(1), rx=True)
    assert target.read_text() == "keep me"
    assert not log.is_symlink()
    assert [m.data for m in can.LogReader(str(log))] == [bytearray([1, 1, 2])]
