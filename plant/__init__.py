"""What the rig is: parameters, axis models, actuators, uncertainty sets and the simulator."""

from plant.errors import InputError
from plant.models import DiscretePlant, TransferFunction, first_principles_pitch
from plant.rig import Actuator, Params, Rig, load_rig
from plant.uncertainty import Scenario, nominal_scenario, scenarios

__all__ = [
    "Actuator",
    "DiscretePlant",
    "InputError",
    "Params",
    "Rig",
    "Scenario",
    "TransferFunction",
    "first_principles_pitch",
    "load_rig",
    "nominal_scenario",
    "scenarios",
]
