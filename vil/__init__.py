"""vil: viewpoint-robust imitation learning (the VIL paper's framework, reproduced and extended)."""

__version__ = "0.1.0"


def _register_gym() -> None:
    try:
        from vil.sim.gym_env import register_envs
    except ImportError:  # gymnasium missing: the rest of vil still works
        return
    register_envs()


_register_gym()
