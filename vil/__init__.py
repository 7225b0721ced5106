"""vil: viewpoint-robust imitation learning (the VIL paper's framework, reproduced and extended)."""

import os as _os

__version__ = "0.1.0"

# Headless rendering unless the user chose a backend: MuJoCo picks its GL backend when it is first
# imported (importing vil imports it), and EGL is the one that works without a display.
_os.environ.setdefault("MUJOCO_GL", "egl")
_os.environ.setdefault("PYOPENGL_PLATFORM", _os.environ["MUJOCO_GL"])


def _register_gym() -> None:
    try:
        from vil.sim.gym_env import register_envs
    except ImportError:  # gymnasium missing: the rest of vil still works
        return
    register_envs()


_register_gym()
