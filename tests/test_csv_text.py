"""``tables.csv_text``, the results tables' CSV writer: the text of ``DataFrame.to_csv(index=False)``, byte for byte."""

import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vs_report import tables

pytestmark = pytest.mark.unit


def _frame(n: int = 7) -> pd.DataFrame:
    rng = np.random.default_rng(3)
    return pd.DataFrame({
        "method": ["ibvs", "2.5d", "kd", "pcsh", "ibvs", "kd", "pcsh"][:n],
        "value": [30.0, -0.0, 0.0, 1e-05, 1e16, 123456789012345680.0, 0.1][:n],
        "trial": np.arange(n, dtype=np.int64) - 3,
        "metric": rng.normal(size=n) * 10.0 ** rng.integers(-8, 8, size=n),
        "flips": [math.nan, 1.0, math.nan, math.inf, -math.inf, 5e-324, 2.0][:n],
        "halt_reason": ["success", None, "a,b", 'say "x"', "line\nbreak", "", "cr\rhere"][:n],
    })


def test_a_results_like_table_gives_pandas_text():
    df = _frame()
    assert tables.csv_text(df) == df.to_csv(index=False)


def test_the_arrow_string_dtype_and_an_empty_table_give_pandas_text():
    df = _frame().astype({"method": "string", "halt_reason": "str"})
    assert tables.csv_text(df) == df.to_csv(index=False)
    empty = _frame().iloc[:0]
    assert tables.csv_text(empty) == empty.to_csv(index=False)


def test_zero_signs_stay_apart():
    text = tables.csv_text(pd.DataFrame({"a": [0.0, -0.0, 0.0], "b": [1, 2, 3]}))
    assert text.splitlines()[1:] == ["0.0,1", "-0.0,2", "0.0,3"]


@pytest.mark.parametrize("df", [
    pd.DataFrame({"only": ["", "x"]}),  # one column: pandas quotes the empty field
    pd.DataFrame({"flag": [True, False], "x": [1.0, 2.0]}),
    pd.DataFrame({"when": pd.to_datetime(["2026-01-01", "2026-01-02"]), "x": [1.0, 2.0]}),
    pd.DataFrame({"mixed": ["a", 1], "x": [1.0, 2.0]}),
    pd.DataFrame({"a,b": [1.0], "x": [2.0]}),
    pd.DataFrame({"f32": np.array([0.1, 0.2], dtype=np.float32), "x": [1.0, 2.0]}),
])
def test_what_it_does_not_cover_is_pandas_own(df):
    assert tables.csv_text(df) == df.to_csv(index=False)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(allow_nan=True, allow_infinity=True, width=64),
                          st.integers(min_value=-2**63, max_value=2**63 - 1),
                          st.one_of(st.none(), st.text(max_size=6))), max_size=12))
def test_any_floats_ints_and_strings_give_pandas_text(rows):
    df = pd.DataFrame({"f": pd.Series([r[0] for r in rows], dtype=float),
                       "i": pd.Series([r[1] for r in rows], dtype=np.int64),
                       "s": pd.Series([r[2] for r in rows], dtype=object)})
    assert tables.csv_text(df) == df.to_csv(index=False)


def test_write_table_writes_that_text(tmp_path):
    df = _frame()
    tables.write_table(df, tmp_path, "t")
    assert (tmp_path / "t.csv").read_bytes() == df.to_csv(index=False).encode()
