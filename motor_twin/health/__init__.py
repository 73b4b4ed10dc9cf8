"""Health monitoring from the estimates (docs/health.md).

The health record of each session (``record``: estimates with a standard error and an
identified flag, ``confidence``), the store (``store``, SQLite), baselines on the recorded
conditions and the detectors (``baseline``, ``detect``, ``assess``), the simulated life of an
axis (``life``), the page (``page``), where one recorded run stands against its axis
(``standing``, for ``motor-twin report``) and the Parquet export (``export``). It reads what
a run reports: nothing in the control loop changes for it. Imported by the CLI only; it
imports the runtime and the batch engine (for the life simulator), never the other way.
"""
