"""Shared fixtures: every ROS process a test starts stays on this machine and on
a ROS domain of its own (held by the launcher's lock files)."""

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"


@pytest.fixture
def ros_env():
    from stepper_sim.graph.launcher import DomainLease
    from stepper_sim.graph.launcher import ros_env as make_env

    lease = DomainLease()
    yield make_env(lease.domain_id)
    lease.release()


def ideal_plant(**over):
    """Validated plant parameters without sensor noise, ADC quantisation or drive trips."""
    from stepper_sim.config import validate_section

    p = {
        "current_noise_std_A": 0.0,
        "current_adc_bits": 0,
        "trip_current_A": 1e308,
        "trip_speed_rad_s": 1e308,
    }
    p.update(over)
    return validate_section("motor_plant", p)


def plant_values(**values):
    """Validated plant parameters: the defaults with ``values``."""
    from stepper_sim.config import validate_section

    return validate_section("motor_plant", values)
