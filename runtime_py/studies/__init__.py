"""Monte Carlo studies of the closed loop (``runtime_py mc``).

:mod:`.mc`: many runs with their own seeds, plant perturbations and faults, on
local worker processes or a Dask cluster, each run written as it ends
(:mod:`.store`), a summary table and histograms. :mod:`.variants`: the
``--vary`` perturbations of the plant and the one seam that turns a variant
into a plant (:func:`.variants.plant_for`). :mod:`.consistency`: the EKF
consistency study (NEES and NIS against their chi-square bands).
"""
