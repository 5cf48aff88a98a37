"""The PC's side of a board: the link (:mod:`runtime_py.pc.link`: codec, client,
authentication), the operator HMI (:mod:`runtime_py.pc.hmi`), a log's animation
(:mod:`runtime_py.pc.animate`) and deployment over SSH (:mod:`runtime_py.pc.deploy`)."""
