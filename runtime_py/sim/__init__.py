"""The closed loop: the loop and its backends (``loop``; in one C call: ``c_loop``),
the plants (``plants``, ``plant_mujoco``), faults on demand (``faults``) and the
reference trajectories (``scenarios``)."""
