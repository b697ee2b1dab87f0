# Beyond the paper: a mixed team inspects a solar-farm-like site in wind, among moving obstacles.
# - Site: six rows of panels (100 m × 4 m, 2.5 m tall) 10 m apart, an access road along the south edge with a
#   maintenance truck driving back and forth on it, and a mobile crane (30 m tall) crossing the site.
# - Two drones survey the whole site at 25 m with photos (area split between them); a third drone flies 6 m
#   above the first ground robot as it drives the aisles (close-up inspection); two car-like ground robots
#   patrol — one serpentines through the five aisles, the other drives the perimeter.
# - Wind: 3 m/s from the west with Dryden-like gusts (σ 1 m/s horizontal, 0.3 m/s vertical).
# - The drones start on the ground, disarmed, and take off (2.5 m) once their navigation is ready; the survey
#   drones land back at their launch points; the inspector follows car1 until 280 s, then returns to its launch
#   point at 10 m and lands there (not on the car).
# Every number here is our choice. Every robot runs on its own navigation (IMU, magnetometer, GNSS, and
# barometer or wheel encoders).
name: solar-farm-inspection
description: 3 drones and 2 ground robots inspect a solar farm among moving obstacles, in wind (our own)
seed: 0
world:
  origin: {lat_deg: 31.9500, lon_deg: 35.9300, alt_m: 800.0}
  wind: {mean: [0.0, 3.0, 0.0], gust_model: dryden, gust_sigma: [1.0, 1.0, 0.3], gust_scale: [50.0, 50.0, 20.0]}
  obstacles:
    - {id: row1, shape: box, position: [20.0, 60.0, 0.0], size: [4.0, 100.0], height: 2.5}
    - {id: row2, shape: box, position: [30.0, 60.0, 0.0], size: [4.0, 100.0], height: 2.5}
    - {id: row3, shape: box, position: [40.0, 60.0, 0.0], size: [4.0, 100.0], height: 2.5}
    - {id: row4, shape: box, position: [50.0, 60.0, 0.0], size: [4.0, 100.0], height: 2.5}
    - {id: row5, shape: box, position: [60.0, 60.0, 0.0], size: [4.0, 100.0], height: 2.5}
    - {id: row6, shape: box, position: [70.0, 60.0, 0.0], size: [4.0, 100.0], height: 2.5}
    - id: truck
      shape: circle
      radius: 2.0
      height: 3.0
      path: {waypoints: [[4.0, -10.0, 0.0], [4.0, 130.0, 0.0]], speed: 2.5, mode: back_and_forth, start_s: 10.0}
    - id: crane
      shape: circle
      radius: 3.0
      height: 30.0
      path: {waypoints: [[95.0, 40.0, 0.0], [-5.0, 80.0, 0.0]], speed: 1.0, mode: once, start_s: 20.0}
robots:
  - {id: survey1, kind: quadrotor, preset: aero, initial: {position: [-5.0, -12.0, 0.0]}, controller: bs,
     state_source: estimated, guidance: &drone {v_lim_xy: 6.0, v_lim_z: 3.0, a_lim_xy: 3.0, a_lim_z: 2.0, rho_0: 6.0,
                                          eta: 5.0, a_max: 3.0, l_max: 4.0}}
  - {id: survey2, kind: quadrotor, preset: aero, initial: {position: [-5.0, -4.0, 0.0]}, controller: bs,
     state_source: estimated, guidance: *drone}
  - {id: inspector, kind: quadrotor, preset: aero, initial: {position: [22.0, -8.0, 0.0]}, controller: pid,
     state_source: estimated, guidance: {k_p_xy: 1.5, v_lim_xy: 5.0, v_lim_z: 2.0, rho_0: 4.0, eta: 2.0, a_max: 3.0,
                                     l_max: 3.0}}
  - {id: car1, kind: ground, preset: outdoor_car, initial: {position: [25.0, -5.0, 0.0], yaw_deg: 90},
     controller: bs, state_source: estimated,
     guidance: &car {k_p_xy: 0.8, v_lim_xy: 3.5, a_lim_xy: 2.0, rho_0: 4.0, eta: 2.0, a_max: 2.0, l_max: 3.0}}
  - {id: car2, kind: ground, preset: outdoor_car, initial: {position: [10.0, -8.0, 0.0], yaw_deg: 90},
     controller: kanayama, state_source: estimated, guidance: *car}
tasks:
  - {type: takeoff, robots: [survey1, survey2, inspector], altitude_m: 2.5}
  - type: survey
    robots: [survey1, survey2]
    polygon: [[14.0, 5.0], [14.0, 115.0], [76.0, 115.0], [76.0, 5.0]]
    altitude_m: 25
    speed: 5.0
    split: balanced
  - {type: land, robots: [survey1, survey2]}
  - {type: track, robot: inspector, target: car1, offset: [0.0, 0.0, -6.0], until_s: 280}
  - {type: return_to_launch, robot: inspector, altitude_m: 10.0, speed: 4.0}
  - type: waypoints
    robot: car1
    speed: 3.0
    corner_radius_m: 4.0
    tolerance_m: 2.0
    waypoints: [[25.0, 0.0, 0.0], [25.0, 115.0, 0.0], [35.0, 115.0, 0.0], [35.0, 5.0, 0.0], [45.0, 5.0, 0.0],
                [45.0, 115.0, 0.0], [55.0, 115.0, 0.0], [55.0, 5.0, 0.0], [65.0, 5.0, 0.0], [65.0, 115.0, 0.0]]
  - type: patrol
    robot: car2
    speed: 3.0
    corner_radius_m: 5.0
    tolerance_m: 2.0
    route: [[10.0, 0.0, 0.0], [10.0, 122.0, 0.0], [82.0, 122.0, 0.0], [82.0, -2.0, 0.0]]
run:
  duration_s: 360
  physics_hz: 1000
  guidance_hz: 20
  log_hz: 10
