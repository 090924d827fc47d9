"""Many closed-loop runs, resumable: speed sweeps and assistance searches.

- `exosim.runs.cells`: one run per cell, its result stored by key (`CellStore`), shared by both.
- `exosim.runs.executors`: where cells run (a local process pool or Ray); `exosim.runs.grids`:
  value lists from the command line.
- `exosim.runs.sweep` / `sweep_report`: every subject × speed × condition, and its summary.
- `exosim.runs.search` / `search_report`: the assistance parameters that save most, and its
  report.
"""
