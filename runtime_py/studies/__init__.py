"""Studies of the closed loop: the robustness tables of ``runtime_py study``
(:mod:`.tables`: faults, mismatch, drive stages; :mod:`.lab`, :mod:`.stuck`), the
board program's software-in-the-loop against the Python loop (:mod:`.sil`), the
legs' demand (:mod:`.legs`), closed-form references and stability
(:mod:`.analysis`), and the Monte Carlo studies (``runtime_py mc``).

:mod:`.mc`: many runs with their own seeds, plant perturbations and faults, on
local worker processes or a Dask cluster, each run written as it ends
(:mod:`.store`), a summary table and histograms. :mod:`.variants`: the
``--vary`` perturbations of the plant and the one seam that turns a variant
into a plant (:func:`.variants.plant_for`). :mod:`.consistency`: the EKF
consistency study (NEES and NIS against their chi-square bands).
"""
