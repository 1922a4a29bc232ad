"""Shot control: the MPC of thesis 5.2 (trajectory prediction engine + SAC / A-SAC).

- ``base``: the Controller interface the rig loop calls per frame;
- ``engine``: future states (eqs 5.10-5.13), launch-line predictions, e_d (eq 5.9);
- ``solvers``: the sampling and secant solvers for the flip delay;
- ``mpc``: :class:`~pipeline.control.mpc.MPCController` (SAC and A-SAC);
- ``oracle``: the oracle controller (true state, exact timing) and fixed-time fires;
- ``evaluation``: closed-loop evaluation shots through the rig loop (stage ``evaluate``);
- ``bench``: the decision-latency benchmark.
"""
