"""Pure guidance maths for the minimum-angle-shift avoidance law: numpy, with the hot loops
(the vehicle model, eq 13, the parameter synthesis's prediction) compiled by numba; no I/O.

Conventions used throughout the package:

* Positions are metres in a local NED frame (x north, y east, z down); velocities m/s.
* Horizontal angles are headings: measured from north toward east, radians. In this plane the
  paper's equations (written for x east, y north, counter-clockwise angles) hold unchanged,
  because they only use the plane's own coordinates; a counter-clockwise turn in the paper's
  frame is a left turn, which is a decreasing heading here.
* Relative quantities follow the paper: ``rel_pos = intruder - ownship`` (where the intruder is
  seen from the ownship) and ``rel_vel = v_ownship - v_intruder`` (eq 4-5's v_rel).
* Side ``+1`` is the tangent at ``los + gamma`` (a right turn in the horizontal NED plane, a dive
  in the vertical plane), side ``-1`` the tangent at ``los - gamma``.
"""

# Before any compiled kernel can load from its cache: flush a cache built from other sources.
import guidance.compiled  # noqa: F401
