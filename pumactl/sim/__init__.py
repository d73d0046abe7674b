"""The closed loop: everything between a scenario plus a :class:`~pumactl.config.RunConfig`
and a run's logs or metrics.

* :mod:`~pumactl.sim.setup`: the plant ``MjModel``, the reference and the disturbance a run
  is set up from;
* :mod:`~pumactl.sim.serial`: :func:`~pumactl.sim.serial.simulate`, one run stepped in
  Python on one ``MjData`` (ideal or through a hardware profile);
* :mod:`~pumactl.sim.lockstep`: :func:`~pumactl.sim.lockstep.simulate_batch`, N runs of one
  timing stepped together on ``mujoco.batch``;
* :mod:`~pumactl.sim.guards`: divergence checks, MuJoCo's warnings routed into Python, the
  memory check before a run;
* :mod:`~pumactl.sim.result`: :class:`~pumactl.sim.result.SimResult`, a run's logs and files.

Users import the public names from :mod:`pumactl.simulate` (serial) and :mod:`pumactl.batch`
(lockstep and the sweep's batch backend); modules inside pumactl import from here.
"""
