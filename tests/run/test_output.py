"""Atomic writing of files and output folders."""

import os

import pytest

from spinal.errors import InputError
from spinal.output import staged_folder, write_all_atomic, write_atomic, write_text_atomic


def test_write_text_atomic_replaces_and_leaves_no_temp(tmp_path):
    target = tmp_path / "a" / "x.csv"
    write_text_atomic(target, "one\n")
    write_text_atomic(target, "two\n")
    assert target.read_text() == "two\n"
    assert [p.name for p in target.parent.iterdir()] == ["x.csv"]


def test_write_atomic_keeps_the_suffix_and_the_usual_permissions(tmp_path):
    seen = []
    target = write_atomic(tmp_path / "upright.mps", lambda tmp: (seen.append(tmp.name), tmp.write_text("NAME\n")))
    assert seen[0].startswith(f".upright.mps.tmp-{os.getpid()}-") and seen[0].endswith(".mps")  # HiGHS: by suffix
    umask = os.umask(0)
    os.umask(umask)
    assert target.stat().st_mode & 0o777 == 0o666 & ~umask                       # not mkstemp's 0600


def test_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "summary.json"
    target.write_text("old")

    def half_then_fail(tmp):
        tmp.write_text("ne")
        raise OSError("disk full")
    with pytest.raises(InputError, match="summary.json.*cannot write the file.*disk full"):
        write_atomic(target, half_then_fail)           # the user's file named, not the temporary
    assert target.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["summary.json"]


def test_write_all_atomic_replaces_none_when_one_fails(tmp_path):
    for name in ("a.csv", "b.csv"):
        (tmp_path / name).write_text("old")

    def fail(tmp):
        raise OSError("disk full")
    with pytest.raises(InputError, match="b.csv"):
        write_all_atomic({tmp_path / "a.csv": lambda tmp: tmp.write_text("new"), tmp_path / "b.csv": fail})
    assert sorted((p.name, p.read_text()) for p in tmp_path.iterdir()) == [("a.csv", "old"), ("b.csv", "old")]


def test_staged_folder_replaces_target_on_success(tmp_path):
    target = tmp_path / "out"
    with staged_folder(target, "test") as stage:
        (stage / "old.txt").write_text("old")
    with staged_folder(target, "test") as stage:
        (stage / "new.txt").write_text("new")
        assert not (target / "new.txt").exists()          # nothing visible before the end
    assert sorted(p.name for p in target.iterdir()) == [".spinal-output.json", "new.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_staged_folder_keeps_earlier_result_on_failure(tmp_path):
    target = tmp_path / "out"
    with staged_folder(target, "test") as stage:
        (stage / "good.txt").write_text("good")
    with pytest.raises(RuntimeError):
        with staged_folder(target, "test") as stage:
            (stage / "half.txt").write_text("half")
            raise RuntimeError("stage failed")
    assert sorted(p.name for p in target.iterdir()) == [".spinal-output.json", "good.txt"]
    assert (target / "good.txt").read_text() == "good"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_staged_folder_refuses_a_folder_that_is_not_an_earlier_output(tmp_path):
    from spinal.errors import InputError
    data = tmp_path / "data"
    data.mkdir()
    (data / "readings.csv").write_text("precious")
    with pytest.raises(InputError, match="holds other files"):
        with staged_folder(data, "run"):
            pass
    assert (data / "readings.csv").read_text() == "precious"
    afile = tmp_path / "a.txt"
    afile.write_text("x")
    with pytest.raises(InputError, match="is a file"):
        with staged_folder(afile, "run"):
            pass
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "data"]


def test_an_earlier_output_holding_files_it_did_not_write_is_refused_and_kept(tmp_path):
    """A user's notes, or an input kept in an earlier output, would go with the folder it replaces."""
    import json

    target = tmp_path / "out"
    with staged_folder(target, "test") as stage:
        (stage / "sub").mkdir()
        (stage / "sub" / "table.csv").write_text("ours")
    marker = json.loads((target / ".spinal-output.json").read_text())
    assert marker["kind"] == "test" and marker["files"] == ["sub/table.csv"]
    (target / "notes.txt").write_text("precious")
    (target / "sub" / "landmarks.csv").write_text("input")
    with pytest.raises(InputError, match="did not write") as caught:
        with staged_folder(target, "test"):
            raise AssertionError("not reached: refused before the work")
    assert "notes.txt" in str(caught.value) and "sub/landmarks.csv" in str(caught.value)
    assert (target / "notes.txt").read_text() == "precious" and (target / "sub" / "table.csv").read_text() == "ours"
    (target / "notes.txt").unlink()
    (target / "sub" / "landmarks.csv").unlink()
    with staged_folder(target, "test") as stage:                  # only its own files: replaced
        (stage / "new.txt").write_text("new")
    assert sorted(p.name for p in target.iterdir()) == [".spinal-output.json", "new.txt"]


def test_an_output_whose_marker_lists_no_files_is_replaced_as_before(tmp_path):
    """Outputs written before the marker listed its files (and studies, written in place) carry no list."""
    from spinal.output import write_marker

    target = tmp_path / "out"
    target.mkdir()
    write_marker(target, "test")
    (target / "table.csv").write_text("old")
    with staged_folder(target, "test") as stage:
        (stage / "table.csv").write_text("new")
    assert (target / "table.csv").read_text() == "new"


def test_a_single_output_written_into_an_output_since_and_unchanged_is_ours(tmp_path):
    """``--record OUT/x.rrd`` is written after the folder is in place and remembered by its hash
    (spinal.output.remember_written): a re-run replaces it; edited, it is the user's and refused.
    File browsers' litter does not count."""
    from spinal.output import remember_written

    target = tmp_path / "out"
    with staged_folder(target, "test") as stage:
        (stage / "table.csv").write_text("ours")
    (target / "x.rrd").write_bytes(b"recording")
    remember_written([target / "x.rrd"])
    (target / ".DS_Store").write_bytes(b"litter")
    with staged_folder(target, "test") as stage:
        (stage / "table.csv").write_text("again")
    (target / "x.rrd").write_bytes(b"recording")
    remember_written([target / "x.rrd"])
    (target / "x.rrd").write_bytes(b"edited by hand")
    with pytest.raises(InputError, match="did not write.*x.rrd"):
        with staged_folder(target, "test"):
            pass
    assert (target / "x.rrd").read_bytes() == b"edited by hand"


def test_an_output_folder_holding_an_input_is_refused(tmp_path):
    from spinal.output import check_not_inside

    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "landmarks.csv").write_text("input")
    with pytest.raises(InputError, match="holds an input"):
        check_not_inside(tmp_path / "out", {"LANDMARKS.csv": tmp_path / "out" / "landmarks.csv"})
    with pytest.raises(InputError, match="inside an input"):
        check_not_inside(tmp_path / "out" / "sub", {"NODES_DIR": tmp_path / "out"})
    check_not_inside(tmp_path / "other", {"LANDMARKS.csv": tmp_path / "out" / "landmarks.csv"})


def test_a_stage_output_may_lie_inside_an_input_folder_but_not_hold_an_input(tmp_path):
    """``spinal equilibrium postures/x.csv --subject . -o out/eq`` from a patient folder: replacing
    out/eq deletes nothing of the subject; ``-o .`` would."""
    from spinal.output import check_inputs_outside

    (tmp_path / "postures").mkdir()
    (tmp_path / "postures" / "x.csv").write_text("posture")
    check_inputs_outside(tmp_path / "out" / "eq", {"--subject": tmp_path, "POSTURE": tmp_path / "postures" / "x.csv",
                                                   "--appliances": None})
    with pytest.raises(InputError, match="holds an input.*--subject"):
        check_inputs_outside(tmp_path, {"--subject": tmp_path})
    with pytest.raises(InputError, match="holds an input.*POSTURE"):
        check_inputs_outside(tmp_path / "postures", {"POSTURE": tmp_path / "postures" / "x.csv"})
