"""camnet vehicle links: where an agent's waypoints go.

`integrator` (world_sim's speed-limited single integrator) is the only vehicle
so far; the MAVLink adapter and the SITL-style quadrotor endpoint land here
(see the MAVLink vehicle-links issue). Vehicles are chosen per config by name.
"""

VEHICLE_KINDS = ("integrator",)
