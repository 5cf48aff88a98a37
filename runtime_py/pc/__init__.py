"""The PC's side of a board: deployment over SSH (:mod:`runtime_py.pc.deploy`)."""
