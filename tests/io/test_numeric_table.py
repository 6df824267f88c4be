import numpy as np
import pytest

from slamstop import FormatError
from slamstop.io.table import read_numeric_rows


def test_reads_rows_and_line_numbers(tmp_path):
    p = tmp_path / "t.txt"
    p.write_text("# header\n1 2 3\n\n4 5 6.5\n")
    a, lines = read_numeric_rows(p, 3, "a b c")
    np.testing.assert_array_equal(a, [[1, 2, 3], [4, 5, 6.5]])
    np.testing.assert_array_equal(lines, [2, 4])


@pytest.mark.parametrize("text,match", [
    ("1 2\n", r"t\.txt:1: expected 3 numbers \(a b c\), got 2 fields"),
    ("1 2 x\n", r"t\.txt:1: not a number"),
    ("# c\n1 2 nan\n", r"t\.txt:2: non-finite value"),
])
def test_errors_name_file_and_line(tmp_path, text, match):
    p = tmp_path / "t.txt"
    p.write_text(text)
    with pytest.raises(FormatError, match=match):
        read_numeric_rows(p, 3, "a b c")


def test_missing_file(tmp_path):
    with pytest.raises(FormatError, match="no such file"):
        read_numeric_rows(tmp_path / "none.txt", 3, "a b c")
