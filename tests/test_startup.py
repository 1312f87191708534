"""Start-up cost: what ``maglev-spd`` imports before a command runs, and the scipy-free filter
design that keeps :mod:`scipy.signal` out of ``gaps``."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from maglev_spd.dsp.shortstator_filters import butter_lowpass, lfilter_zi

#: Cut-offs [fraction of Nyquist]: a grid plus the CLI's 1 kHz at 5 and 10 kHz sampling.
CUTOFFS = [*np.linspace(0.002, 0.998, 200).tolist(), 1000.0 / 2500.0, 1000.0 / 5000.0]


@pytest.mark.parametrize("order", range(1, 9))
def test_butter_lowpass_and_lfilter_zi_equal_scipy_bit_for_bit(order: int) -> None:
    # The same numbers, not merely close: the filtered gaps, hence every joint event, stay
    # exactly what scipy's design gave.
    from scipy.signal import butter
    from scipy.signal import lfilter_zi as scipy_lfilter_zi

    for wn in CUTOFFS:
        b_ref, a_ref = butter(order, wn)
        b, a = butter_lowpass(order, wn)
        zi = lfilter_zi(b, a)
        for got, ref in ((b, b_ref), (a, a_ref), (zi, scipy_lfilter_zi(b_ref, a_ref))):
            assert got.dtype == ref.dtype and got.shape == ref.shape
            assert np.array_equal(got, ref), (order, wn)


def test_lfilter_zi_normalises_a0() -> None:
    from scipy.signal import lfilter_zi as scipy_lfilter_zi

    b, a = np.array([0.5, 1.0, 0.25]), np.array([2.0, -0.5, 0.1])
    assert np.array_equal(lfilter_zi(b, a), scipy_lfilter_zi(b, a))


#: Modules a command imports when it needs them, never merely to be registered: plotting,
#: the live stack, file-format extras, the numeric stack and the algorithm/evaluation code.
LAZY = (
    "matplotlib",
    "starlette",
    "uvicorn",
    "websockets",
    "can",
    "cantools",
    "asammdf",
    "dask",
    "distributed",
    "duckdb",
    "scipy",
    "numba",
    "numpy",
    "pyarrow",
    "pydantic",
    "rich.table",
    "rich.progress",
    "maglev_spd.evaluation",
    "maglev_spd.fleet",
    "maglev_spd.live",
    "maglev_spd.longstator",
    "maglev_spd.shortstator",
)


def imported_after(code: str) -> list[str]:
    """The :data:`LAZY` modules in ``sys.modules`` after running ``code`` in a fresh
    interpreter."""
    probe = f"import json, sys\n{code}\nprint(json.dumps(sorted(sys.modules)))"
    res = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    loaded = set(json.loads(res.stdout.splitlines()[-1]))
    return [m for m in LAZY if m in loaded]


def test_registering_every_command_imports_no_heavy_module() -> None:
    code = "import maglev_spd.cli"
    assert imported_after(code) == []


def test_help_imports_no_heavy_module() -> None:
    code = (
        "from maglev_spd.cli import main\ntry:\n    main(['--help'])\nexcept SystemExit:\n    pass"
    )
    assert imported_after(code) == []


def test_switch_keeps_pandas_out_and_the_guard_is_undone(tmp_path) -> None:
    """pyarrow imports pandas at its first numpy conversion; ``switch`` hides it (the same
    output), and the guard leaves the interpreter as it was."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    k = np.arange(200)
    phase = np.mod(0.5 * k, 60.0)
    count = (0.5 * k // 60).astype(np.int64) + 100
    table = pa.table({"t": k * 5e-4, "s1_phase": phase, "s1_count": count,
                      "s2_phase": phase, "s2_count": count - 3})  # fmt: skip
    pq.write_table(table, tmp_path / "r.parquet")
    code = (
        "from maglev_spd.cli import main\n"
        f"main(['switch', {str(tmp_path / 'r.parquet')!r}, '-o', "
        f"{str(tmp_path / 'o.parquet')!r}])\n"
        "import sys\nassert not any(type(f).__name__ == '_NoPandas' for f in sys.meta_path)"
    )
    res = subprocess.run(
        [sys.executable, "-c", f"import json, sys\n{code}\nprint(json.dumps(sorted(sys.modules)))"],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stderr
    assert "pandas" not in json.loads(res.stdout.splitlines()[-1])
    assert pq.read_table(tmp_path / "o.parquet").num_rows == 200


def test_pandas_guard_applies_to_the_offline_commands_only() -> None:
    from maglev_spd.pandas_guard import COMMANDS

    assert {"switch", "gaps", "fuse", "evaluate"} <= COMMANDS
    assert not {"batch", "track", "report", "live"} & COMMANDS
