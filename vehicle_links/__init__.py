"""camnet vehicle links: where an agent's waypoints go.

Per robot (`[[robots]] vehicle.kind`): world_sim's speed-limited integrator,
a SITL-style quadrotor endpoint camnet starts (`sitl_quad`, around the
autopilot of `quad`), or an external MAVLink autopilot, both driven by the
adapter of `mavlink_link`; `vehicles` is the interface world_sim flies
through and `frames` the one place ENU meets NED.
"""

VEHICLE_KINDS = ("integrator", "sitl", "mavlink")
