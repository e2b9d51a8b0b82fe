"""Profile files that are not what the loop can play: each is a ProfileError naming the file and field, never a traceback."""

from __future__ import annotations

from pathlib import Path

import pytest

from runtime.profile import ProfileError, read_profile


def test_a_profile_that_is_not_utf8_is_a_profile_error(tmp_path: Path) -> None:
    path = tmp_path / "garbage.csv"
    path.write_bytes(b"t,pitch\n0,0\n1,\xb010\n2,0\n")  # 0xb0 is the degree sign in Latin-1, no UTF-8 start byte
    with pytest.raises(ProfileError) as info:
        read_profile(path)
    assert (info.value.source, info.value.field, info.value.value) == (str(path), "(file)", "byte 0xb0 at offset 14")
    assert "UTF-8" in info.value.expected and "\n" not in str(info.value)


def test_a_field_over_the_csv_size_limit_is_a_profile_error(tmp_path: Path) -> None:
    path = tmp_path / "long.csv"
    path.write_text("t,pitch\n0,0\n1," + "1" * 200_000 + "\n2,0\n")
    with pytest.raises(ProfileError) as info:
        read_profile(path)
    assert (info.value.source, info.value.field) == (str(path), "(syntax)")
    assert "field limit" in str(info.value.value) and "\n" not in str(info.value)


def test_a_number_too_large_for_a_float_is_not_finite(tmp_path: Path) -> None:
    path = tmp_path / "big.csv"
    path.write_text("t,pitch\n0,0\n1," + "9" * 400 + "\n2,0\n")
    with pytest.raises(ProfileError) as info:
        read_profile(path)
    assert info.value.field == "line 3: pitch" and info.value.expected == "a finite number"


def test_times_going_back_name_the_first_bad_line_not_the_column(tmp_path: Path) -> None:
    path = tmp_path / "back.csv"
    rows = [f"{k / 100:g},{k % 3}" for k in range(2000)]
    rows[700] = "6.98,1"  # line 703 (a comment, then the header): not after line 702's 6.99
    path.write_text("# a comment line is a line too\nt,u_pitch\n" + "\n".join(rows) + "\n")
    with pytest.raises(ProfileError) as info:
        read_profile(path)
    assert (info.value.field, info.value.value) == ("t", 6.98)
    assert info.value.expected == "strictly increasing times (line 703 is not after line 702)"
    assert len(str(info.value)) < 200


def test_a_negative_first_time_names_its_line(tmp_path: Path) -> None:
    path = tmp_path / "neg.csv"
    path.write_text("t,pitch\n-1,0\n1,10\n2,0\n")
    with pytest.raises(ProfileError) as info:
        read_profile(path)
    assert (info.value.field, info.value.value, info.value.expected) == ("t", -1.0, "times >= 0 (line 2)")
