# The paper's outdoor monitoring mission with two car-like ground robots (Drones 2022, §6.3; MATH_SPEC
# §10.5.3): both robots patrol different campus paths at the same time at 5 m/s and return to their start.
# The paper: path lengths ≈ 1770 m and ≈ 2390 m, completion times 390 s and 490 s (launch to the first
# waypoint and the return included).
#
# The paper shows the routes only on a map of the Hashemite University campus; these are synthetic
# rectangular-block routes of the same lengths (1770 m and 2390 m, including the leg back to the start),
# given in latitude/longitude about an origin on that campus (32.1030 N, 36.1830 E, 580 m; approximate).
# Corners are rounded with a 6 m radius (a car-like robot cannot turn in place). Each robot localises with
# its own IMU, magnetometer, GNSS and wheel encoders through the odometry fusion.
name: paper-ugv-patrol
description: Two car-like robots patrol campus routes of ~1770 m and ~2390 m at 5 m/s (paper §6.3)
seed: 0
world:
  origin: {lat_deg: 32.1030, lon_deg: 36.1830, alt_m: 580.0}
robots:
  - id: car1
    kind: ground
    preset: outdoor_car
    initial: {position: [0.0, 4.0, 0.0], yaw_deg: 90}
    controller: bs
    state_source: estimated
    guidance: {k_p_xy: 0.5, v_lim_xy: 5.5, a_lim_xy: 2.5, rho_0: 5.0, eta: 5.0, l_max: 5.0}
  - id: car2
    kind: ground
    preset: outdoor_car
    initial: {position: [-4.0, 0.0, 0.0], yaw_deg: 180}
    controller: bs
    state_source: estimated
    guidance: {k_p_xy: 0.5, v_lim_xy: 5.5, a_lim_xy: 2.5, rho_0: 5.0, eta: 5.0, l_max: 5.0}
tasks:
  - type: patrol
    robots: [car1, car2]
    speed: 5.0
    corner_radius_m: 6.0
    tolerance_m: 3.0
    return_to_start: true
    routes_ll:
      - [[32.1030, 36.1865513], [32.1051764, 36.1865514], [32.1051763, 36.1889663], [32.1022744, 36.1889661],
         [32.1022745, 36.1830]]
      - [[32.1006054, 36.1830], [32.1006054, 36.1787803], [32.1047959, 36.1787801], [32.1047959, 36.181312],
         [32.1065919, 36.181312], [32.1065919, 36.1844067], [32.1030, 36.1844066]]
paper:
  car1: {mission_time_s: 390, route_length_m: 1770}
  car2: {mission_time_s: 490, route_length_m: 2390}
run:
  duration_s: 600
  physics_hz: 1000
  guidance_hz: 20
  log_hz: 10
