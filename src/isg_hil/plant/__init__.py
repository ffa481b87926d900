"""The powertrain plant, equations 1-8: engine+ISG inertia, Karnopp clutch, 5-speed gearbox and
final drive, vehicle with road load and friction brakes, battery state of charge."""

from isg_hil.plant.battery import Battery
from isg_hil.plant.engine import EngineModel
from isg_hil.plant.isg import IsgModel
from isg_hil.plant.powertrain import Actuators, Plant, PlantState
from isg_hil.plant.vehicle import VehicleModel

__all__ = ["Actuators", "Battery", "EngineModel", "IsgModel", "Plant", "PlantState", "VehicleModel"]
