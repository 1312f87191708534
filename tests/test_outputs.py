"""The safe-write path (``maglev_spd.outputs``): temp file, fsync, rename; staged sets."""

from pathlib import Path

import numpy as np
import pytest

from maglev_spd.errors import OutputError
from maglev_spd.outputs import atomic_path, check_outputs, output_set, write_text
from maglev_spd.recording import write_table


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path: Path) -> None:
    target = tmp_path / "a.csv"
    target.write_text("old\n")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("writer died")
    assert target.read_text() == "old\n" and list(tmp_path.iterdir()) == [target]


def test_a_set_commits_all_or_nothing(tmp_path: Path) -> None:
    a, b = tmp_path / "a.parquet", tmp_path / "sub" / "b.csv"
    a.write_text("old a")
    with pytest.raises(KeyboardInterrupt), output_set():
        write_table({"x": np.arange(3)}, a)
        write_table({"x": np.arange(3)}, b)
        assert a.read_text() == "old a" and not b.exists()  # staged, not visible
        raise KeyboardInterrupt
    assert a.read_text() == "old a" and not (tmp_path / "sub").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.parquet"]
    with output_set():
        write_table({"x": np.arange(3)}, a)
        with output_set():  # a nested set joins the outer one
            write_text(b, "new b")
        assert not b.exists()
    assert a.read_bytes()[:4] == b"PAR1" and b.read_text() == "new b"


def test_outputs_that_are_inputs_or_each_other_are_refused(tmp_path: Path) -> None:
    inp = tmp_path / "in.parquet"
    inp.write_text("input")
    (tmp_path / "alias.parquet").symlink_to(inp)
    for outs in ([inp], [tmp_path / "alias.parquet"], [tmp_path / "o.csv", tmp_path / "o.csv"]):
        with pytest.raises(OutputError):
            check_outputs(outs, [inp])
    with pytest.raises(OutputError, match="is a file"):
        check_outputs([], [], out_dirs=[inp])
    with output_set(inputs=[inp]), pytest.raises(OutputError, match="is also an input"):
        write_text(tmp_path / "alias.parquet", "x")  # caught at staging time as well
    assert inp.read_text() == "input"
