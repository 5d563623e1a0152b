"""The tables a spec compares with: the paper's (``table2``, ``table3``, shipped in ``nestedctl/data``)
or a CSV file of the same layout (``freq_hz``, ``F_<system>``, ``P_<system>_mm``).

Read by the resolver (:mod:`nestedctl.spec`), not by the spec's validators: a validator reads no file.
"""

from __future__ import annotations

import io
import math
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd

from nestedctl.catalog import PAPER_TABLES
from nestedctl.errors import ConfigError
from nestedctl.fields import show
from nestedctl.files import read_text


def _cell_number(cell: object) -> float:
    """A table cell as a number (NaN where it is none): Python's float, so that a cell beyond the float
    range reads as inf whatever pandas' version (its own parser gives NaN there before 2.2)."""
    try:
        return float(str(cell))
    except ValueError:
        return math.nan


def load_paper_table(name: str, base: Path | None = None) -> pd.DataFrame:
    """A published table: ``table2`` / ``table3`` (shipped with the package) or a CSV file path.

    A file must be a regular UTF-8 CSV file with a ``freq_hz`` column of frequencies > 0 and
    numbers (or empty cells) elsewhere; anything else is a :class:`ConfigError` naming the cell.
    """
    if name in PAPER_TABLES:
        with resources.files("nestedctl.data").joinpath(PAPER_TABLES[name]).open() as fh:
            return pd.read_csv(fh)
    path = Path(name)
    if not path.is_absolute() and base is not None:
        path = base / path
    if "\0" not in name and not path.exists() and not path.is_symlink():
        raise ConfigError(f"outputs.compare: {name!r} is neither table2, table3 nor an existing CSV file")
    text = read_text(path, f"outputs.compare: {name!r}")
    try:
        df = pd.read_csv(io.StringIO(text), dtype=str)  # each cell as written, for the messages
    except (pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        reason = " ".join(str(exc).split())  # pandas ends its message with a newline: one line
        raise ConfigError(f"outputs.compare: {name!r} is not a readable CSV table ({reason})") from None
    if "freq_hz" not in df.columns:
        raise ConfigError(f"outputs.compare: {name!r} needs a freq_hz column (and F_<system>, P_<system>_mm)")
    for col in df.columns:
        cells = df[col].str.strip().replace({"True": "1", "False": "0"})  # a table that sweep wrote (steady_*)
        num = cells.map(_cell_number).astype(float)  # Python's float: 1e400 is inf with every pandas
        text_cell = num.isna() & df[col].notna()
        bad = text_cell | np.isinf(num)
        if col == "freq_hz":
            bad |= num.isna() | (num <= 0)
        elif str(col).startswith("F_"):
            bad |= (num < 0) | (num > 100)
        if bad.any():
            i = int(np.flatnonzero(bad.to_numpy())[0])
            why = ("is not finite" if np.isinf(num.iloc[i]) else "must be a frequency > 0 Hz" if col == "freq_hz"
                   else "is not a number" if text_cell.iloc[i] else "must be an F between 0 and 100 (%)")
            raise ConfigError(f"outputs.compare: {name!r} line {i + 2}, column {col}: {show(df[col].iloc[i])} {why}")
        df[col] = num
    dup = df["freq_hz"].duplicated(keep="first")
    if dup.any():
        i = int(np.flatnonzero(dup.to_numpy())[0])
        first = int(np.flatnonzero((df["freq_hz"] == df["freq_hz"].iloc[i]).to_numpy())[0])
        raise ConfigError(f"outputs.compare: {name!r} line {i + 2}, column freq_hz: {df['freq_hz'].iloc[i]:g} Hz "
                          f"is given twice (also on line {first + 2}); give each frequency once")
    return df
