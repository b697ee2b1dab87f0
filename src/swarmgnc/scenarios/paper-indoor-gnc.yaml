# The paper's indoor GNC mission (Drones 2022, §6.2, Figs. 10–11; MATH_SPEC §10.4): a drone tracks a ground
# robot driving a 4 × 4 m square and then a 1.2 m circle, while a second drone hovers at a corner of the
# square (and later flies across it). The tracking drone must avoid it at about t = 20 s and again at about
# t = 38 s, while the second drone approaches.
#
# The paper gives the square's size, the circle's radius, the hover point (−1.5, −1.5, 1.2) m and the times
# of the two encounters. Everything else is our choice (MATH_SPEC §10.4's consistent default):
# - coordinates: the paper's (x, y) are used as (north, east); heights become z = −h (NED);
# - the square's corners (−1.5, −1.5), (2.5, −1.5), (2.5, 2.5), (−1.5, 2.5); the ground robot starts at
#   (2.5, 2.5) and drives at 0.4 m/s, reaching the hover corner at t ≈ 20 s and finishing the square at
#   t ≈ 40 s, then one lap of the circle of radius 1.2 m about (0.5, 0.5);
# - the tracking drone flies 1.2 m above the ground robot (the hovering drone's height, so avoidance is
#   needed), with a stiffer attraction (k_p = 2 s⁻²) than MATH_SPEC's default;
# - the travelling drone starts 1 m from its corner, holds it until t = 32 s, then flies toward
#   (2.5, 2.5, 1.2) at 0.6 m/s, crossing the tracker's path near t ≈ 38–42 s;
# - motion capture at 120 Hz, 1 mm / 0.2°, 10 ms latency; potential-field defaults of MATH_SPEC §6 except the
#   repulsion gain of both drones, η = 0.5 m³/s² instead of 0.2: with MATH_SPEC's 0.2 the drones, whose real
#   dynamics lag their references, still never touch (0.73 m between centres for a 0.6 m sum of radii) but
#   enter the Ge–Cui undefined region twice; with 0.5 they never do.
name: paper-indoor-gnc
description: A drone tracks a ground robot on a square and a circle, avoiding a second drone (paper §6.2)
seed: 0
world: {}
robots:
  - id: ugv
    kind: ground
    preset: indoor_diffdrive
    initial: {position: [2.5, 2.5, 0.0], yaw_deg: -90}
    controller: bs
    state_source: mocap
  - id: tracker
    kind: quadrotor
    preset: aero
    initial: {position: [2.5, 2.5, -1.2]}
    controller: bs
    state_source: mocap
    guidance: {k_p_xy: 2.0, eta: 0.5}
  - id: traveller
    kind: quadrotor
    preset: aero
    initial: {position: [-2.2, -2.2, -1.2]}
    controller: bs
    state_source: mocap
    guidance: {eta: 0.5}
tasks:
  - type: waypoints
    robot: ugv
    speed: 0.4
    tolerance_m: 0.3
    waypoints:
      - [2.5, -1.5, 0.0]
      - [-1.5, -1.5, 0.0]
      - [-1.5, 2.5, 0.0]
      - [2.5, 2.5, 0.0]
      - [1.3485, 1.3485, 0.0]
      - [1.1, 1.5392, 0.0]
      - [0.8106, 1.6591, 0.0]
      - [0.5, 1.7, 0.0]
      - [0.1894, 1.6591, 0.0]
      - [-0.1, 1.5392, 0.0]
      - [-0.3485, 1.3485, 0.0]
      - [-0.5392, 1.1, 0.0]
      - [-0.6591, 0.8106, 0.0]
      - [-0.7, 0.5, 0.0]
      - [-0.6591, 0.1894, 0.0]
      - [-0.5392, -0.1, 0.0]
      - [-0.3485, -0.3485, 0.0]
      - [-0.1, -0.5392, 0.0]
      - [0.1894, -0.6591, 0.0]
      - [0.5, -0.7, 0.0]
      - [0.8106, -0.6591, 0.0]
      - [1.1, -0.5392, 0.0]
      - [1.3485, -0.3485, 0.0]
      - [1.5392, -0.1, 0.0]
      - [1.6591, 0.1894, 0.0]
      - [1.7, 0.5, 0.0]
      - [1.6591, 0.8106, 0.0]
      - [1.5392, 1.1, 0.0]
      - [1.3485, 1.3485, 0.0]
  - type: track
    robot: tracker
    target: ugv
    offset: [0.0, 0.0, -1.2]
  - {type: goto, robot: traveller, position: [-1.5, -1.5, -1.2], speed: 0.5}
  - {type: hover, robot: traveller, position: [-1.5, -1.5, -1.2], until_s: 32}
  - {type: goto, robot: traveller, position: [2.5, 2.5, -1.2], speed: 0.6, start_s: 32}
paper:  # the paper's tracking accuracy of the tracking drone against the ground robot (units as printed)
  tracker: {mse_xy: 0.173, mse_z: 0.046, mse_vxy: 0.125}
run:
  duration_s: 75
  physics_hz: 1000
  guidance_hz: 50
  log_hz: 50
