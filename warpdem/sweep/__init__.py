"""Parameter sweeps of hopper scenes on Dask (``warpdem sweep``, ``warpdem sweep-report``).

- :mod:`warpdem.sweep.spec`: the sweep file (base scene, grid / points / random sample,
  repeats over ``scene.seed``), validated against the base scene before anything runs.
- :mod:`warpdem.sweep.execute`: one Dask task per run on an embedded cluster (one worker per
  GPU, or per CPU core) or an existing scheduler; resumable, every result on disk at once.
- :mod:`warpdem.sweep.table`: the combined table (CSV, Parquet with pyarrow).
- :mod:`warpdem.sweep.report`: plots and a Markdown page from the table.

Dask is imported only inside the functions that use it.
"""

from warpdem.sweep.spec import Point, Sweep, SweepError, load_sweep

__all__ = ["Point", "Sweep", "SweepError", "load_sweep"]
