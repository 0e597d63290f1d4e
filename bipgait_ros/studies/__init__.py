"""Design studies (no ROS): robot variants x speeds on Dask, resumable (``bipgait sweep``).

* :mod:`.variants`: numeric fields of the robot file by dotted path, the variants.
* :mod:`.store`: the output directory, what is settled, the Parquet table.
* :mod:`.sweep`: the Dask task per variant and the client that runs a study.
* :mod:`.plots`: against-speed plots and the energy heat map.
* :mod:`.seed`: a sweep's gaits as the node's seed table (``seed_dir``).

Dask, distributed, pandas and pyarrow (the ``sweep`` extra) are imported where used, so
the seed table works without them.
"""
