# The single-drone version of paper-survey-3 (Drones 2022, §6.3; MATH_SPEC §10.5.2): the paper's ≈ 87,000 m²
# campus area surveyed by one drone in ≈ 330 s (vs ≈ 160 s with three: see paper-survey-3).
#
# The same synthetic pentagon of 87,000 m² in latitude/longitude as paper-survey-3 (the paper shows the area only
# on a campus map), the same camera (73.7° × 53.1°), altitude 80 m, 20 % side and forward overlap and 6 m/s; the
# drone starts on the ground at the polygon's southern corner, takes off (to 2.5 m, PX4's takeoff) once its
# navigation is ready, surveys, and lands back at its launch point. The survey time (the paper's figure) is the
# survey task's: the climb from 2.5 m to 80 m, the transit and the return to above the launch point, as in the
# paper; the takeoff and the landing are not in it. The drone flies on its own navigation (IMU, magnetometer,
# GNSS, barometer).
name: paper-survey-1
description: One drone surveys an ~87,000 m² campus area with photos (paper §6.3)
seed: 0
world:
  origin: {lat_deg: 32.1030, lon_deg: 36.1830, alt_m: 580.0}
robots:
  - {id: d1, kind: quadrotor, preset: aero, initial: {position: [0.0, 0.0, 0.0]}, controller: bs, state_source: estimated,
     guidance: &outdoor {k_p_xy: 1.0, k_p_z: 1.0, a_lim_xy: 3.0, a_lim_z: 2.0, v_lim_z: 4.0, rho_0: 5.0, eta: 5.0,
                         a_max: 3.0, l_max: 5.0}}
tasks:
  - {type: takeoff, robot: d1, altitude_m: 2.5}
  - type: survey
    robots: [d1]
    polygon_ll: [[32.103, 36.183], [32.1033578, 36.1862579], [32.1052363, 36.1864682], [32.105952, 36.1842612],
                 [32.1045207, 36.1825796]]
    altitude_m: 80
    side_overlap: 0.2
    forward_overlap: 0.2
    speed: 6.0
  - {type: land, robot: d1}
paper:
  mission: {mission_time_s: 330, photos: 24}
run:
  duration_s: 600
  physics_hz: 1000
  guidance_hz: 20
  log_hz: 10
