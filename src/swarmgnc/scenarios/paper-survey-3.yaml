# The paper's outdoor area survey by three drones (Drones 2022, §6.3; MATH_SPEC §10.5.2): an area of
# ≈ 87,000 m² split into three portions, each covered with a lawn-mower pattern, 24 photos in total, in
# ≈ 160 s with three drones (vs ≈ 330 s with one: see paper-survey-1).
#
# The paper shows the area only on a campus map; this is a synthetic pentagon of 87,000 m² in
# latitude/longitude about an origin on the Hashemite University campus (approximate). Our choices: survey
# altitude 80 m, a Phantom-4-Pro-like camera (73.7° × 53.1°), 20 % side and forward overlap, 6 m/s, the three
# drones launched side by side at the polygon's southern corner, the area split so that the three routes
# (transit included) take about the same time. The drones start on the ground, disarmed: each takes off
# (to 2.5 m, PX4's takeoff) once its navigation is ready, flies its share and lands back at its launch point.
# The survey time (the paper's figure) is the survey task's: the climb from 2.5 m to 80 m, the transit to each
# share and the return to above the launch point, as in the paper; the takeoff and the landing are not in it.
# Each drone flies on its own navigation (IMU, magnetometer, GNSS, barometer).
name: paper-survey-3
description: Three drones survey an ~87,000 m² campus area with photos (paper §6.3)
seed: 0
world:
  origin: {lat_deg: 32.1030, lon_deg: 36.1830, alt_m: 580.0}
robots:
  - {id: d1, kind: quadrotor, preset: aero, initial: {position: [0.0, -8.0, 0.0]}, controller: bs, state_source: estimated,
     guidance: &outdoor {k_p_xy: 1.0, k_p_z: 1.0, a_lim_xy: 3.0, a_lim_z: 2.0, v_lim_z: 4.0, rho_0: 5.0, eta: 5.0,
                         a_max: 3.0, l_max: 5.0}}
  - {id: d2, kind: quadrotor, preset: aero, initial: {position: [0.0, 0.0, 0.0]}, controller: bs, state_source: estimated,
     guidance: *outdoor}
  - {id: d3, kind: quadrotor, preset: aero, initial: {position: [0.0, 8.0, 0.0]}, controller: bs, state_source: estimated,
     guidance: *outdoor}
tasks:
  - {type: takeoff, robots: [d1, d2, d3], altitude_m: 2.5}
  - type: survey
    robots: [d1, d2, d3]
    polygon_ll: [[32.103, 36.183], [32.1033578, 36.1862579], [32.1052363, 36.1864682], [32.105952, 36.1842612],
                 [32.1045207, 36.1825796]]
    altitude_m: 80
    side_overlap: 0.2
    forward_overlap: 0.2
    speed: 6.0
    split: balanced
  - {type: land, robots: [d1, d2, d3]}
paper:
  mission: {mission_time_s: 160, photos: 24}
run:
  duration_s: 600
  physics_hz: 1000
  guidance_hz: 20
  log_hz: 10
