"""loop_closures.csv: the one codec's columns, its exact bytes, and reading back what it wrote."""

from __future__ import annotations

import math

import pytest

from fusion_slam.io.closures_csv import (
    CLOSURE_COLUMNS,
    CLOSURE_DTYPE,
    REQUIRED_COLUMNS,
    ClosureCsvError,
    read_closures_csv,
    write_closures_csv,
)
from fusion_slam.types import ClosureDecision

# The file as the run logs have written it since the heading sigmas were logged (CRLF: csv module).
GOLDEN = (
    "query,match,query_t_us,match_t_us,score,accepted,reason,fitness,rmse_m,dx_m,dy_m,dyaw_rad,"
    "correction_m,ambiguity,heading_only,ridge,sigma_across_m,sigma_along_m,ridge_yaw_rad,"
    "sigma_yaw_rad,yaw_spread_rad\r\n"
    "3,1,3000,1000,0.71,1,ok,0.9,0.05,1.0,-2.5,0.1,0.2,0.5,0,0,0.11,0.12,0.3,0.04,0.07\r\n"
    '4,0,4000,0,0.6,0,"gate, far",nan,nan,nan,nan,nan,nan,nan,0,0,nan,nan,nan,nan,nan\r\n'
    "5,2,5000,2000,0.3333333333333333,0,heading,nan,nan,nan,nan,-0.25,nan,nan,1,1,0.2,1.5,-1.0,"
    "nan,nan\r\n"
)


def _decisions() -> list[ClosureDecision]:
    return [
        ClosureDecision(
            3,
            1,
            3000,
            1000,
            0.71,
            True,
            "ok",
            0.9,
            0.05,
            1.0,
            -2.5,
            0.1,
            0.2,
            0.5,
            sigma_across_m=0.11,
            sigma_along_m=0.12,
            ridge_yaw_rad=0.3,
            sigma_yaw_rad=0.04,
            yaw_spread_rad=0.07,
        ),
        ClosureDecision(4, 0, 4000, 0, 0.6, False, "gate, far"),
        ClosureDecision(
            5,
            2,
            5000,
            2000,
            1 / 3,
            False,
            "heading",
            heading_only=True,
            dyaw_rad=-0.25,
            ridge=True,
            sigma_across_m=0.2,
            sigma_along_m=1.5,
            ridge_yaw_rad=-1.0,
        ),  # fmt: skip
    ]


def test_written_bytes_are_the_known_layout(tmp_path):
    path = tmp_path / "loop_closures.csv"
    write_closures_csv(path, _decisions())
    assert path.read_bytes() == GOLDEN.encode()


def test_columns_are_the_decision_fields_and_cover_the_table():
    assert CLOSURE_COLUMNS[: len(REQUIRED_COLUMNS)] == REQUIRED_COLUMNS
    assert REQUIRED_COLUMNS[-1] == "accepted" and CLOSURE_COLUMNS[-1] == "yaw_spread_rad"
    assert set(CLOSURE_DTYPE.names) <= set(CLOSURE_COLUMNS)


def test_read_back_equals_what_was_written(tmp_path):
    path = tmp_path / "loop_closures.csv"
    write_closures_csv(path, _decisions())
    back = read_closures_csv(path)
    for got, want in zip(back, _decisions(), strict=True):
        for name in CLOSURE_COLUMNS:
            a, b = getattr(got, name), getattr(want, name)
            assert a == b or (math.isnan(a) and math.isnan(b)), name


def test_an_older_file_without_heading_only_or_ridge_reads(tmp_path):
    path = tmp_path / "old.csv"
    path.write_text("query,match,query_t_us,match_t_us,score,accepted\n1,0,10,0,,true\n")
    (d,) = read_closures_csv(path)
    assert d.accepted and not d.heading_only and math.isnan(d.score) and d.reason == ""
    assert not d.ridge and math.isnan(d.sigma_across_m) and math.isnan(d.ridge_yaw_rad)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("query,match,query_t_us,match_t_us,score\n", "missing columns \\['accepted'\\]"),
        ("query,match,query_t_us,match_t_us,score,accepted\n1,0,10,0,0.5,maybe\n", ":2: bad row"),
    ],
)
def test_a_bad_file_is_one_error_naming_it(tmp_path, text, message):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ClosureCsvError, match=message):
        read_closures_csv(path)
    with pytest.raises(ClosureCsvError, match="missing loop-closure table"):
        read_closures_csv(tmp_path / "absent.csv")
