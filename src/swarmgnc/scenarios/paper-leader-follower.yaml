# The paper's outdoor leader–follower mission (Drones 2022, §6.3; MATH_SPEC §10.5.1): three drones launched
# from the same place; the leader flies four waypoints at an average horizontal speed of about 10 m/s and two
# followers keep a nearly constant distance to it at different heights; no collisions; 140 s.
#
# The paper gives neither the waypoints nor the heights: ours are a 350 m × 420 m loop at 40 m (followers at
# 45 m and 50 m, offset 20 m south and 15 m west / east of the leader in the world frame, so that a constant
# distance is a reachable goal on the corners too — in the leader's heading frame the outer follower would
# have to fly 1.5 times the leader's speed through each corner), corners rounded with
# a 50 m radius (2.2 m/s² of centripetal acceleration at 10.5 m/s). Potential-field gains scaled for
# 10 m/s as MATH_SPEC §10.5.1 suggests (v_lim 12 m/s, ρ0 8 m, a_max 4 m/s²; η = 20 m³/s² so that the repulsion at a few metres matches the indoor one's strength).
# The three drones start on the ground, disarmed, and take off (to 2.5 m, PX4's takeoff) once their navigation
# is ready; the leader then flies the loop and returns to its launch point to land; the followers keep the
# formation (down with the leader as it lands: they stop 5 m and 10 m above the ground) until 240 s, then land
# where they are. The mission time (the paper's 140 s) is the leader's loop: from its start to its last
# waypoint, the takeoff and the landings not in it.
# Each drone flies on its own navigation (IMU, magnetometer, GNSS, barometer through the complementary
# filters), with independent sensor errors.
name: paper-leader-follower
description: A leader drone flies four waypoints at ~10 m/s, two followers keep formation (paper §6.3)
seed: 0
robots:
  - {id: leader, kind: quadrotor, preset: aero, initial: {position: [0.0, 0.0, 0.0]}, controller: bs,
     state_source: estimated, guidance: &fast {v_lim_xy: 12.0, v_lim_z: 4.0, a_lim_xy: 4.0, a_lim_z: 2.0, a_max: 4.0,
                                          rho_0: 8.0, eta: 20.0, l_max: 5.0}}
  - {id: follower1, kind: quadrotor, preset: aero, initial: {position: [-6.0, -6.0, 0.0]}, controller: bs,
     state_source: estimated, guidance: *fast}
  - {id: follower2, kind: quadrotor, preset: aero, initial: {position: [-6.0, 6.0, 0.0]}, controller: bs,
     state_source: estimated, guidance: *fast}
tasks:
  - {type: takeoff, robots: [leader, follower1, follower2], altitude_m: 2.5}
  - type: waypoints
    robot: leader
    speed: 10.5
    corner_radius_m: 50.0
    tolerance_m: 8.0
    waypoints:
      - [350.0, 0.0, -40.0]
      - [350.0, 420.0, -40.0]
      - [0.0, 420.0, -40.0]
      - [0.0, 30.0, -40.0]
  - type: follow_leader
    robots: [follower1, follower2]
    leader: leader
    offsets: [[-20.0, -15.0, -5.0], [-20.0, 15.0, -10.0]]
    heading_frame: false
    until_s: 240
  - {type: return_to_launch, robot: leader, altitude_m: 40.0, speed: 5.0}
  - {type: land, robots: [follower1, follower2]}
paper:
  mission: {mission_time_s: 140}
run:
  duration_s: 300
  physics_hz: 1000
  guidance_hz: 20
  log_hz: 10
