"""The shared validated CSV reader."""

import pytest

from spinal.errors import InputError
from spinal.tables import Column, read_table

SCHEMA = [Column("id", "str"), Column("value", minimum=0.0), Column("n", "int", optional=True),
          Column("flag", "bool", optional=True)]


def write(tmp_path, text):
    path = tmp_path / "t.csv"
    path.write_text(text)
    return path


def test_reads_types_and_skips_comments(tmp_path):
    path = write(tmp_path, "# doc\nid,value,n,flag\na,1.5,2,true\n# mid\nb,0,3,false\n")
    frame = read_table(path, SCHEMA, key=["id"])
    assert list(frame["id"]) == ["a", "b"] and frame["value"].tolist() == [1.5, 0.0]
    assert frame["flag"].tolist() == [True, False] and frame.attrs["lines"] == [3, 5]


@pytest.mark.parametrize("text, fragment", [
    ("id,value\na,-1\n", "row 1 (line 2), column 'value': out of range"),
    ("id,value\na,x\n", "column 'value': not a number"),
    ("id,value\na,inf\n", "not finite"),
    ("id,value\na,1\na,2\n", "row 2 (line 3), column 'id': duplicate id"),
    ("id\na\n", "column 'value': missing column"),
    ("id,value,zzz\na,1,2\n", "column 'zzz': unknown column"),
    ("id,value\na,1,3\n", "wrong number of cells"),
    ("id,value\n,1\n", "column 'id': empty cell"),
    ("id,value,flag\na,1,maybe\n", "not a boolean"),
    ("", "no header line"),
    ("id,value\na,0_5\n", "not a number"),
    ("id,value\n" + "a" * 200_000 + ",1\n", "line 2: not a CSV line"),      # beyond the csv module's field limit
])
def test_errors_name_row_and_column(tmp_path, text, fragment):
    with pytest.raises(InputError) as info:
        read_table(write(tmp_path, text), SCHEMA, key=["id"])
    message = str(info.value)
    assert fragment in message and "t.csv" in message and "\n" not in message


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="file not found"):
        read_table(tmp_path / "nope.csv", SCHEMA)


def test_byte_order_mark_is_not_part_of_the_first_column(tmp_path):
    path = tmp_path / "t.csv"
    path.write_bytes("id,value\na,1\n".encode("utf-8-sig"))
    assert list(read_table(path, SCHEMA).columns) == ["id", "value"]


@pytest.mark.parametrize("quaternion, found", [((float("nan"), 1.0, 0.0, 0.0), "nan"), ((2.0, 0.0, 0.0, 0.0), "2.0")],
                         ids=["nan", "long"])
def test_unit_quaternions_flag_the_first_bad_row(quaternion, found):
    """A NaN component is not skipped (pandas' sum would give a unit norm for (NaN, 1, 0, 0))."""
    import pandas as pd

    from spinal.tables import unit_quaternions

    frame = pd.DataFrame([(1.0, 0.0, 0.0, 0.0), quaternion], columns=["qw", "qx", "qy", "qz"])
    with pytest.raises(InputError, match=f"row 2.*column 'qw'.*quaternion not of unit length.*found '?{found}"):
        unit_quaternions(frame)
    assert unit_quaternions(frame.iloc[:1]) is not None
