"""check_out_dir: an output folder that is a file, sits under one, or cannot be written is one
ConfigError naming the key, the path and why; a good one is left as it was."""

from __future__ import annotations

import os

import pytest

from scenegrasp.config import ConfigError
from scenegrasp.utils.jobs import check_out_dir, out_dir_lock


@pytest.fixture
def a_file(tmp_path):
    path = tmp_path / "a_file.txt"
    path.write_text("x\n")
    return path


@pytest.mark.parametrize(
    ("relative", "words"),
    [("{file}", ["is a file"]),
     ("{file}/x", ["sits under {file}", "which is a file"]),
     ("{file}/x/y/z", ["sits under {file}"]),
     ("/proc/scenegrasp_x", ["cannot be written", "creating it in /proc failed"]),
     ("/proc/scenegrasp_x/y", ["cannot be written"]),
     ("/proc", ["cannot be written", "writing a file in it failed"])],
)  # fmt: skip
def test_unusable_folder_is_refused_in_one_line(a_file, relative, words):
    path = relative.replace("{file}", str(a_file))
    with pytest.raises(ConfigError) as err:
        check_out_dir(path, "out_dir")
    message = str(err.value)
    assert "\n" not in message
    assert message.startswith(f"out_dir={path} ")
    for word in words:
        assert word.replace("{file}", str(a_file)) in message, message


def test_dangling_link_is_named(tmp_path):
    link = tmp_path / "link"
    os.symlink(tmp_path / "nowhere", link)
    with pytest.raises(ConfigError, match="a link to nothing"):
        check_out_dir(link, "out_dir")


def test_good_folders_pass_and_nothing_is_left_behind(tmp_path):
    existing = tmp_path / "existing"
    existing.mkdir()
    assert check_out_dir(existing) == existing
    assert list(existing.iterdir()) == []  # the probe file is gone
    new = tmp_path / "new" / "a" / "b"
    assert check_out_dir(new) == new
    assert not (tmp_path / "new").exists()  # the folders made to try are removed again


def test_relative_path_is_made_absolute(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert check_out_dir("rel/out") == tmp_path / "rel" / "out"


def test_key_and_what_name_the_setting(a_file):
    with pytest.raises(ConfigError, match=r"^hydra\.run\.dir="):
        check_out_dir(a_file, "hydra.run.dir")
    with pytest.raises(ConfigError, match=r"^--json x: its folder"):
        check_out_dir(a_file, what="--json x: its folder")


def test_out_dir_lock_refuses_an_unusable_folder(a_file, tmp_path):
    with pytest.raises(ConfigError, match="sits under"), out_dir_lock(a_file / "x"):
        pass
    with out_dir_lock(tmp_path):
        assert (tmp_path / ".lock").is_file()
    assert not (tmp_path / ".lock").exists()
