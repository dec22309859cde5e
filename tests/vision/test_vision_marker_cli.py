"""`autoland marker`: bad output paths, huge rasters and duplicate pad ids fail first.

Each is a one-line ``Error: ...`` with exit status 2, and nothing is written.
"""

from __future__ import annotations

from pathlib import Path

import click
import pytest
from click.testing import CliRunner

from ardrone_autoland.cli import main
from ardrone_autoland.cli.marker import MAX_PNG_MEGAPIXELS, _check_png_size
from ardrone_autoland.vision.printable import marker_sheet


def _run(*args: str) -> tuple[int, str]:
    res = CliRunner().invoke(main, ["marker", *args])
    assert res.exception is None or isinstance(res.exception, SystemExit), res.exception
    return res.exit_code, res.output


def _one_error_line(output: str) -> str:
    lines = [line for line in output.splitlines() if line.strip()]
    assert len(lines) == 1, output
    assert lines[0].startswith("Error: ")
    return lines[0]


def test_missing_output_folder_fails_before_any_work(tmp_path: Path) -> None:
    out = tmp_path / "missing_dir" / "m.svg"
    code, output = _run("-o", str(out))
    assert code == 2
    assert "missing_dir" in _one_error_line(output) and "does not exist" in output
    assert not out.parent.exists()
    code, output = _run("-o", str(tmp_path))  # a folder, not a file name
    assert code == 2


def test_huge_png_is_refused_with_the_dpi_that_fits(tmp_path: Path) -> None:
    out = tmp_path / "m.png"
    code, output = _run("--size-m", "50", "-o", str(out))
    assert code == 2
    line = _one_error_line(output)
    assert "megapixels" in line and "--dpi" in line and "SVG" in line
    assert not out.exists()
    # The suggested DPI passes the check (not written: it is still ~150 MB of raster).
    dpi = int(line.split("--dpi ")[1].split()[0])
    assert dpi >= 1
    _check_png_size(marker_sheet(7, 50.0), dpi)
    with pytest.raises(click.ClickException):
        _check_png_size(marker_sheet(7, 50.0), dpi + 1)
    # The same marker as SVG is fine at any size.
    code, output = _run("--size-m", "50", "-o", str(tmp_path / "m.svg"))
    assert code == 0, output
    assert MAX_PNG_MEGAPIXELS >= 139  # A0 at 300 dpi still fits


def test_pad_main_id_colliding_with_a_small_id_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "pad.svg"
    code, output = _run("--pad", "--id", "100", "-o", str(out))
    assert code == 2
    line = _one_error_line(output)
    assert "--id 100" in line and "100-115" in line and "--first-small-id" in line
    assert not out.exists()
    code, output = _run("--pad", "--id", "100", "--first-small-id", "101", "-o", str(out))
    assert code == 0, output  # 101..116: no collision


def test_non_positive_sizes_are_one_line_errors(tmp_path: Path) -> None:
    for args in (["--size-m", "0"], ["--dpi", "-3"], ["--pad", "--small-size-m", "0"]):
        code, output = _run(*args, "-o", str(tmp_path / "m.png"))
        assert code == 2
        _one_error_line(output)
