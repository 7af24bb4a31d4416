"""ExoGlove sim layer: the glove, a passive hand and the Table 3 objects in MuJoCo.

The gymnasium environment `exoglove/Grasp-v0` is registered in any interpreter where the
project is installed, as soon as gymnasium is imported (`sim.gymnasium_plugin`; MuJoCo is
loaded only when it is made), and again by importing `sim`:

    import gymnasium as gym
    env = gym.make("exoglove/Grasp-v0")         # ENV_ID
    env = gym.make("sim:exoglove/Grasp-v0")     # MAKE_ID: also where the plugin is not installed
"""

import os

# Off-screen rendering: with no X display, use EGL unless the user chose a backend
# (MUJOCO_GL must be set before mujoco is first imported).
if not os.environ.get("DISPLAY") and "MUJOCO_GL" not in os.environ:
    os.environ["MUJOCO_GL"] = "egl"

from sim.gymnasium_plugin import ENV_ID, register_grasp_env  # noqa: E402

MAKE_ID = f"sim:{ENV_ID}"
"""The id `gymnasium.make` accepts in any interpreter: it imports `sim`, which registers."""

SIM_VERSION = "7"
"""Version of the grasp scene's dynamics, stored in every policy checkpoint; bump it on any
change that alters what a controller meets (geometry, placement, contact or solver
settings). 1: the sim as merged before it was versioned ("unversioned" in old
checkpoints). 2: the paper bowl placed clear of the hand (`layout.BOWL_TURN_RAD`) and a
1 ms physics step (`SimCfg.timestep_s`). 3: the silicone finger sleeves grip at 1.5, not 1.0
(`SimCfg.pad_friction`). 4: the tripod's ring and little fingers rest at 0.2 of their
stroke, not 0.8 (`glove.grasps`); the pen sits 3 mm further out
(`layout.TRIPOD_DISTAL_SHIFT_M`); the orange and the tennis ball sit where
`layout.POWER_GRASP_SHIFT_M` says; the paper bowl lies on the index's side of the pinch
(`layout.BOWL_TURN_RAD`). 5: the firmware in the loop (`SimCfg.actuators`): the firmware's
control core drives the actuator model, the hand and object load the nuts, forces are the
firmware's estimates from filtered current, the joints carry the model's reflected inertia
and back-EMF instead of the paper's actuator damping; an episode ends on a firmware fault the
grasp runner would safe-stop on (`glove.device.STOP_FAULTS`). 6: every object at its grasp's
natural spot (`sim.scene.placement`: no offsets chosen from a controller's results; the bowl's
body at `layout.BOWL_BODY_ANGLE_RAD`); the firmware's POSITION mode is current-limited to 30 %
of the force limit, so position-held digits rest on an object instead of stalling on it.
7: the thumb's FSR pad faces where the thumb presses (+y of its distal phalanx: it flexes
about z), so its fingertip sensor reads its contacts; it read 0 N in every grasp before."""

register_grasp_env()
