# paper-indoor-gnc (src/swarmgnc/scenarios/paper-indoor-gnc.yaml, whose header explains the mission) with the
# travelling drone a hexarotor: the `hexarotor` preset, six rotors in a hex-X frame given as data
# (docs/plant.md). One team of three shapes: a ground robot, a quadrotor (17 states) and a hexarotor
# (19 states), each shape in its own fleet block. Run: swarmgnc run docs/examples/hexarotor-indoor.yaml
name: hexarotor-indoor-gnc
description: paper-indoor-gnc with the travelling drone a hexarotor (a quad, a hex and a ground robot)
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
    preset: hexarotor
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
