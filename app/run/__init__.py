"""Everything that steps a closed loop: the generic runner and its compiled kernels.

- :mod:`app.run.loop`: the generic sample-by-sample runner (``Lane``, ``Trace``), any plant.
- :mod:`app.run.control_laws_jit`: the control laws compiled, each once, as inline helpers of
  every kernel below (bit-equal to :mod:`controllers`).
- :mod:`app.run.batch1dof`: the 1-DOF loop for N lanes at once (the stability map).
- :mod:`app.run.fast1dof`: the fused 1-DOF loop, one lane of the batch, bit-identical to
  :mod:`app.run.loop`.
- :mod:`app.run.arm_lanes`: the arm's joint-space lanes and :mod:`app.run.joint_servo_kernel`, the
  compiled servo + admittance sample that they call.
- :mod:`app.run.task_space`: task-space lanes (a Cartesian virtual object, IK in
  :mod:`app.run.task_ik`, compiled in :mod:`app.run.task_kernel`); :mod:`app.run.task_jt`,
  the transpose-Jacobian form.
- :mod:`app.run.warm`: fills numba's on-disk cache of every kernel (``psmc-tuner warm``).
"""
