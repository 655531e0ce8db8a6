"""A corpus of bad input files: each is refused with its exact message (the file, the line where
known, the key as written, the value), and via ``simulate --params BAD --out DIR`` with exit
code 2, that message, and no DIR (issue 11's first three bullets, the file cases)."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from ev3drive.errors import ParameterError
from ev3drive.ident.logs import read_log

runner = CliRunner()
ALLOW = "pass --allow-implausible (allow_implausible=True) to use it anyway"


def _one_line(text: str) -> str:
    return " ".join(text.split())


# --- motor logs: plain numbers and file lines -----------------------------------------------

def _log_lines() -> list[str]:
    lines = ["# logged on the brick", "time_s,command,angle", ""]
    lines += [f"{0.01 * k:.2f},{30 if (k // 10) % 2 == 0 else -30},{k}" for k in range(40)]
    return lines


@pytest.mark.parametrize(("line", "text", "message"), [
    (11, "0.06,-30,7", "time_s = 'log.csv:11: 0.06': repeated time stamp"),
    (13, "0.05,30,1", "time_s = 'log.csv:13: 0.05 after 0.08': time stamps go backwards "
                      "(not monotonic)"),
    (16, "0.12,nan,3", "log = 'log.csv:16': NaN or infinite value in ['0.12', 'nan', '3']"),
    (21, "0.17,30", "log = 'log.csv:21': has 2 cells, header 3"),
])
def test_log_errors_name_the_file_line_with_plain_numbers(tmp_path: Path, line: int, text: str,
                                                          message: str) -> None:
    lines = _log_lines()
    lines[line - 1] = text  # the comment and the blank line make file lines != data rows
    (tmp_path / "log.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(ParameterError) as exc:
        read_log(tmp_path / "log.csv")
    assert str(exc.value) == message
    assert "np.float64" not in str(exc.value)
