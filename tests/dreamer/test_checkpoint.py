import pytest

from dreamer.checkpoint import WriteError, atomic_write


def test_atomic_write_replaces_the_whole_file(tmp_path):
    path = tmp_path / "file"
    atomic_write(path, "first")
    atomic_write(path, b"second")
    assert path.read_bytes() == b"second" and not (tmp_path / "file.tmp").exists()


def test_a_failed_write_names_the_path_and_keeps_the_old_file(tmp_path):
    path = tmp_path / "checkpoint.pt"
    atomic_write(path, b"old")
    (tmp_path / "checkpoint.pt.tmp").mkdir()  # writing the temporary file fails
    with pytest.raises(WriteError, match="could not write .*checkpoint.pt"):
        atomic_write(path, b"new")
    assert path.read_bytes() == b"old"
