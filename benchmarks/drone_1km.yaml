# A drone 998.9 m from the origin and one at it, both on estimated state, each flying the same 38.4 m leg
# (issue 10, "a drone at 1 km from the origin flies its route from where it is"): swarmgnc run benchmarks/drone_1km.yaml
name: drone-1km
seed: 3
world: {}
robots:
  - {id: d1, kind: quadrotor, preset: aero, initial: {position: [700.0, -714.0, 0.0], yaw_deg: 30}, controller: bs, state_source: estimated}
  - {id: d2, kind: quadrotor, preset: aero, initial: {position: [0.0, 0.0, 0.0]}, controller: bs, state_source: estimated}
tasks:
  - {type: takeoff, robots: [d1, d2], altitude_m: 5.0}
  - {type: goto, robot: d1, position: [730.0, -690.0, -5.0], speed: 2.0}
  - {type: goto, robot: d2, position: [30.0, 24.0, -5.0], speed: 2.0}
  - {type: land, robots: [d1, d2]}
run: {duration_s: 120, physics_hz: 1000, guidance_hz: 50, log_hz: 10, stop_when_done: true}
