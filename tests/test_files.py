"""Atomic writes and a full disk: the old file survives, and the error says what happened."""

import errno
import logging
import os
import shutil

import pytest

from jaxlc.config import load_config
from jaxlc.files import DiskFullError, atomic_write, free_bytes, is_disk_full, write_text
from jaxlc.harness import checkpoint  # noqa: F401 - installs the log filter under test
from jaxlc.harness.memory import check_disk, config_state_bytes


def test_disk_full_is_recognised_through_wrappers():
    assert is_disk_full(OSError(errno.ENOSPC, "No space left on device"))
    assert is_disk_full(OSError(errno.EDQUOT, "Disk quota exceeded"))
    # orbax / tensorstore: a ValueError carrying the OS's text
    assert is_disk_full(ValueError("RESOURCE_EXHAUSTED: Failed to write 409 bytes: No space left on device"))
    try:
        try:
            raise OSError(errno.ENOSPC, "full")
        except OSError as inner:
            raise RuntimeError("while saving") from inner
    except RuntimeError as outer:
        assert is_disk_full(outer)
    assert not is_disk_full(OSError(errno.EACCES, "Permission denied"))
    assert not is_disk_full(ValueError("shape mismatch"))


def test_a_write_into_a_full_disk_keeps_the_old_file_and_names_the_path(tmp_path):
    path = tmp_path / "eval.json"
    write_text(path, "old")

    def full(f):
        f.write("new, half")
        raise OSError(errno.ENOSPC, "No space left on device")

    with pytest.raises(DiskFullError, match="eval.json") as caught:
        atomic_write(path, full)
    assert caught.value.errno == errno.ENOSPC and str(caught.value).startswith("no space left")
    assert path.read_text() == "old" and os.listdir(tmp_path) == ["eval.json"]  # no temporary file left


def test_free_bytes_measures_the_nearest_existing_parent(tmp_path, monkeypatch):
    asked = []
    real = shutil.disk_usage
    monkeypatch.setattr(shutil, "disk_usage", lambda path: asked.append(path) or real(path))
    assert free_bytes(tmp_path / "not" / "yet" / "made") > 0
    assert asked == [str(tmp_path)]  # the folder that exists, not a missing one


def test_check_disk_refuses_without_room_for_the_first_checkpoint_and_warns_short_of_all(tmp_path):
    cfg = load_config("smoke")
    need = config_state_bytes(cfg)
    first, full = need["state"] - need["replay"], need["state"]
    with pytest.raises(MemoryError, match="first checkpoint needs about"):
        check_disk(cfg, str(tmp_path), free=first - 1)
    kept = cfg.train.keep_checkpoints + 1
    warning = check_disk(cfg, str(tmp_path), free=first + 1)
    assert warning is not None and "--resume" in warning and kept * full > first + 1
    assert check_disk(cfg, str(tmp_path), free=kept * full) is None


def test_orbax_workers_disk_full_reports_are_dropped_and_other_errors_kept(caplog):
    with caplog.at_level(logging.ERROR, logger="absl"):
        logging.getLogger("absl").error("_SignalingThread.run() raised: RESOURCE_EXHAUSTED: No space left on device")
        logging.getLogger("absl").error("something else broke")
    assert [r.getMessage() for r in caplog.records] == ["something else broke"]
