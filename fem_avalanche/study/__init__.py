"""Studies made of many computations: growth rates from 2D runs (``growth``), convergence studies
(``verification``), sweeps and their Dask ensembles (``sweep``, ``ensemble``)."""
