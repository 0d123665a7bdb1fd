"""seaeye_calib.frame_names: the spellings of one frame that the readers pair."""

from __future__ import annotations

from seaeye_calib.frame_names import base_name, norm, unique_by_base


def test_norm_and_base_name():
    assert norm("./frames/a.jpg") == "frames/a.jpg"
    assert norm("frames\\sub\\..\\a.jpg") == "frames/a.jpg"
    assert base_name("C:\\rec\\frames\\a.jpg") == "a.jpg" == base_name("frames/a.jpg") == base_name("a.jpg")


def test_unique_by_base_leaves_shared_base_names_out():
    files = ["camA/f1.png", "camB/f1.png", "camB/f2.png"]
    assert unique_by_base(files) == {"f2.png": "camB/f2.png"}
    assert unique_by_base(range(3), lambda k: files[k]) == {"f2.png": 2}
    assert unique_by_base([]) == {}
