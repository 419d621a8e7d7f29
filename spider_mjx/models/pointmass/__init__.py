"""Experiment I: the naive-physics point-mass spider (paper section 3), batched and jitted.

What is simulated
    Generalised coordinates, not free particles: the cephalothorax's position (x, y, z), its
    heading (yaw about the vertical) and 32 joint angles, four per leg (vertical hip, horizontal
    hip, knee, ankle). Forward kinematics places 33 point masses from them: the cephalothorax C
    and, per leg, the hip H, knee K, ankle A and foot F. The 8 hips sit on a ring of radius
    ``hip_radius_m`` just below C, at azimuths +-20, +-60, +-100, +-140 degrees from the forward
    axis +x (40 degree spacing, the layout of the paper's Experiment II), turning with the yaw.
    The segments H-K, K-A, A-F have fixed lengths (they are rigid by construction, not springs).
    The vertical hip angle raises or lowers the femur, the horizontal hip angle swings the leg
    about the vertical (positive swings towards the front on both sides, so mirror legs share
    commands for mirror motion), and knee and ankle bend the leg within its vertical plane. Angles
    are measured from the rest pose; a stiff one-sided spring stops each joint beyond its limit.

What it leaves out, and why
    * The body cannot pitch or roll: its orientation is its heading alone, as in the paper's
      naive physics, where the cephalothorax is one point carried by the legs. A spider that would
      tip over in the rigid model here keeps its body level and lets its legs take the load.
    * The inertia is a constant diagonal: each coordinate's mass or moment of inertia is taken
      from the rest pose (the whole mass for the body's translation, the masses distal to a joint
      about that joint), and the coupling terms of a full mass matrix (Coriolis, centrifugal,
      reaction between coordinates) are dropped. So a leg swung in the air does not shove the
      body back: only external forces (gravity and the ground, mapped onto every coordinate
      through the kinematics) move the cephalothorax, which moves as the whole spider's centre
      of mass would under them, while the legs' momentum relative to it is not carried over. This keeps each
      sub-step a handful of element-wise operations per coordinate (the batch runs as the last
      axis of every array), which is what makes large populations cheap on a GPU.

Muscles (4 per leg, 32): the paper's eq. (2) relates a muscle's length to its joint's angle,
    L(theta) = sqrt((a + r (1 - sin theta))^2 + (r cos theta)^2),
    with joint radius r and anchor gap a. Its shortest and longest lengths are L at the joint's
    limits +-theta_max (hip: the paper's 60 degree arc, +-30 degrees), and a command p in [0, 1]
    sets the target length by eq. (1) as intended, L* = Lmin + p (Lmax - Lmin). The muscle is a
    spring-damper on its own length, U = 1/2 k (L(theta) - L*)^2 with damping c dL/dt, which acts
    on its joint's angle as the generalised force -dU/dtheta (eq. (3) applied to the muscle
    length) minus the damping.

Forces: gravity 9.8 m/s^2 on every point mass; the ground (z = 0, or the terrain's height) under every point: a one-sided
    normal spring-damper (penetration about 1 mm under the body's weight) and Coulomb friction by
    stick-slip anchors: a point touching down is tied to its touchdown point by a tangential
    spring-damper, and slides (its anchor dragged along) when that force would exceed mu * F_n.
    So a stance foot swept backwards pushes the body forward, a foot at rest does not creep, and
    the weight is carried by whatever touches the ground. Each point's force reaches the
    coordinates through the transpose of the kinematics' Jacobian.

Integration: semi-implicit Euler on the coordinates, ``substeps`` per 10 ms control tick (default
5, dt = 2 ms).

Control: (32, 100) table of commands in [0, 1], muscle order per leg (vertical hip, horizontal
hip, upper leg, lower leg), legs L1..L4 then R1..R4 front to back; column j is applied during
tick j mod 100 of the table's run, so the table repeats every second (one control period). A
candidate is dropped 1 mm above the ground in its rest pose (heading ``start_heading_rad``),
settles for ``settle_s`` holding the table's first column, runs the table unscored for
``warmup_s``, and is then scored over ``duration_s`` (``ScoredWindow``).

Terms returned by ``evaluate`` (one (B,) array each; scored window only). "Forward" is the start
heading (+x unless ``start_heading_rad`` turns it), "lateral" 90 degrees to its left.
    forward_velocity (m/s, forward displacement of C over the window / duration), lateral_drift (m,
    signed lateral displacement of C), heading_change (rad), turn_rate (rad/s, heading_change / duration),
    path_speed (m/s, C's displacement along its own heading summed tick by tick / duration: the speed along a
    curved path, negative walking backwards), energy (J, the paper's sum over muscles
    and ticks of 1/2 k x^2 with x the muscle's displacement from its rest length L(0)), smoothness
    (Eu of the table), height_mean (m, C above the ground under it), airborne_fraction (ticks with
    no foot on the ground), duty_factor (mean fraction of ticks each foot that can touch the ground is
    on it), lowest_up, highest_up, fallen, righting_time and upright_after (the body's up axis:
    always 1, 1, 0, 0 and 1 here, since the body cannot pitch or roll), and steadiness (m, the spread of the
    forward displacement per control period).

Lost legs and terrain (``Conditions``): an amputated leg's four points have no mass (no weight, and
the body's inertia is the rest's), touch nothing and are not drawn, and its muscles give no force
(its control rows do nothing); a limp leg keeps its mass and contacts but its muscles give no
force or energy (its joint stops still hold); a held leg (occupied, as if carrying something) keeps its mass,
touches nothing, and its muscles pull it to a fixed raised pose (femur at its hip stop, tibia straightened to its knee
stop) whatever its control rows say. On terrain other than flat the ground's spring
pushes along the height function's normal (``physics.ground_reaction``), and the start is raised until every
point clears the ground under it.

The package, one module per concern: ``config`` (``PointMassConfig``), ``geometry`` (eq. 2, coordinates, points and
the kinematics), ``physics`` (forces, sub-steps, ticks, the start), ``rollout`` (the scored terms and their gradients,
the replay records) and ``spider`` (``PointMassSpider``, presets, capabilities, drawing, ``load``).
"""

from spider_mjx.models.pointmass.config import MUSCLE_NAMES, PointMassConfig
from spider_mjx.models.pointmass.geometry import Geometry, muscle_angle, muscle_length
from spider_mjx.models.pointmass.spider import (CAPABILITIES, DEFAULT_CONTROLS, DEFAULT_PRESET, PRESETS,
                                                SETTINGS_OF_EARLIER_RUNS, PointMassSpider, load)

__all__ = ["CAPABILITIES", "DEFAULT_CONTROLS", "DEFAULT_PRESET", "MUSCLE_NAMES", "PRESETS", "SETTINGS_OF_EARLIER_RUNS",
           "Geometry", "PointMassConfig", "PointMassSpider", "load", "muscle_angle", "muscle_length"]
