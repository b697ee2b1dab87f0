"""The ground-robot controllers by name, with the class of their parameters: the scenario schema checks a
robot's gains against it and sim.ground_loop runs the controller it names."""

from swarmgnc.control import ugv_backstepping, ugv_kanayama, ugv_pid

UGV_PARAMS = {
    ugv_backstepping.NAME: ugv_backstepping.BacksteppingUGVParams,
    ugv_kanayama.NAME: ugv_kanayama.KanayamaParams,
    ugv_pid.NAME: ugv_pid.PIDUGVParams,
}
