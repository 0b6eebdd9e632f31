"""One flight, in three rooms that the data passes through in turn:

- :mod:`~offboard.flight.sequence`: the script (connect, wait for an armable vehicle and a settled estimate,
  prestream, OFFBOARD and arm, land, wait for disarm) and what interrupts it (Ctrl-C, a lost link, a take-over);
- :mod:`~offboard.flight.control_loop`: each control sample in, one setpoint (or none) out, every step recorded;
  the failsafe policy it applies is :func:`offboard.failsafe.check_step`;
- :mod:`~offboard.flight.status`: the live status line of the flying plan.
"""
