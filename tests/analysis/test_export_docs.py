"""Tidy exports that document themselves (issue 15.6): rounded to the board's 1 us, every
column's type, unit, meaning and levels in the sidecar and the parquet metadata."""

import json
import re

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from batak.analysis.export import META_KEY, export_table, write_csv
from batak.analysis.schema import COLUMNS, rounded, unit

TIME_UNITS = {"ms": 3, "ms/trial": 3, "s": 6}


def test_times_are_rounded_to_the_microsecond(tmp_path):
    df = pd.DataFrame({"mean_ms": [892.8990600000001, 0.1 + 0.2, np.nan]})
    write_csv(rounded(df, "trials").reindex(columns=["mean_ms"]), tmp_path / "x.csv")
    assert (tmp_path / "x.csv").read_text() == "mean_ms\n892.899\n0.3\n\n"


@pytest.mark.parametrize("name", ["hits", "trials", "stable", "adaptation", "samples"])
def test_no_float_noise_in_time_columns(known, tmp_path, name):
    store, _ = known
    path = export_table(store, name, "csv", tmp_path / f"{name}.csv")
    cells = pd.read_csv(path, dtype=str, keep_default_na=False)
    for col in cells:
        places = TIME_UNITS.get(unit(col) or "")
        if places is None or col.endswith("_us"):
            continue
        decimals = cells[col].str.extract(r"\.(\d+)$")[0].dropna().str.len()
        assert (decimals <= places).all(), (col, cells[col][decimals.idxmax()])


@pytest.mark.parametrize("name", ["hits", "trials", "stable", "adaptation", "samples"])
def test_every_column_has_type_unit_meaning_and_levels(known, tmp_path, name):
    store, _ = known
    side = export_table(store, name, "csv", tmp_path / f"{name}.csv")
    meta = json.loads(side.with_suffix(".meta.json").read_text())
    parquet = export_table(store, name, "parquet", tmp_path / f"{name}.parquet")
    pmeta = json.loads(pq.read_schema(parquet).metadata[META_KEY])
    assert pmeta["columns"] == meta["columns"]
    assert list(meta["columns"]) == [c for c, _, _ in COLUMNS[name]]
    for col, doc in meta["columns"].items():
        assert doc["type"] in ("string", "integer", "float64", "float32", "boolean"), col
        assert doc["description"], col
        if re.search(r"_(ms|s|m)$", col):
            assert doc["unit"], col
    if "mapping" in meta["columns"]:
        assert set(meta["columns"]["mapping"]["levels"]) == {"none", "A", "B"}
    if name == "adaptation":
        cols = meta["columns"]
        assert cols["mean_slope_ms_per_trial"]["unit"] == "ms/trial"
        assert cols["curve_rate_per_trial"]["unit"] == "1/trial"
        assert cols["curve_exponent"]["unit"] == "1"  # one name, one unit, whatever the model
        assert "sd_ms" not in cols and "mean_trial_sd_ms" in cols  # as in stable
    if name == "samples":
        assert meta["columns"]["theta_h1"]["type"] == "float32"
        assert meta["columns"]["theta_dot_cmd1"]["unit"] == "rad/s"


def test_unblinded_exports_keep_the_code_and_the_name(known_unblinded, tmp_path):
    store, _ = known_unblinded
    path = export_table(store, "trials", "csv", tmp_path / "t.csv")
    meta = json.loads(path.with_suffix(".meta.json").read_text())
    levels = meta["columns"]["mapping"]["levels"]
    assert "code A" in levels["joint"] and "code B" in levels["task"]
    assert meta["mapping_codes"] == {"A": "joint", "B": "task"}
