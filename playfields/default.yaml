# Playfield definition (see pipeline/playfield.py for every key and its unit).
# Frame: origin at the left flipper pivot, x right, y up the playfield, metres; angles in degrees CCW from +x.
name: default
description: 'Standard modern playfield, 20.25 x 45 in, 7 deg: two flippers, two slingshots, three pop bumpers,
  left ramp return feeding the left flipper from the side, targets A-D after thesis Fig 5.14.'
table:
  width: 0.514
  length: 1.143
  incline_deg: 7.0
  gravity: 9.8
  x_min: -0.16
  x_max: 0.354
  y_min: -0.2
  y_max: 0.943
physics:
  dt: 0.001
  slide_friction: 0.09
  rolling_damping: 0.01
  solver_iterations: 4
  flipper_iterations: 6
  max_travel_fraction: 0.5
ball:
  radius: 0.0135
  mass: 0.08
materials:
  wood:
    elasticity: 0.5
    friction: 0.3
  metal:
    elasticity: 0.4
    friction: 0.15
  rubber:
    elasticity: 0.8
    friction: 0.6
  flipper_rubber:
    elasticity: 0.6
    friction: 0.6
  plastic:
    elasticity: 0.6
    friction: 0.3
  plunger_tip:
    elasticity: 0.0
    friction: 0.5
coil:
  torque: 2.4
  ramp_s: 0.03
  ramp_start_fraction: 0.5
  hold_torque: 0.8
  return_torque: 0.25
  eos_deg: 6.0
  eos_torque_fraction: 0.5
  stop_restitution: 0.3
  rest_restitution: 0.1
  strength_sigma: 0.02
  mass: 0.06
  moment: 0.0003
flippers:
  left:
    pivot: [0, 0]
    rest_deg: -31.0
    up_deg: 20.0
    length: 0.064
    base_radius: 0.0115
    tip_radius: 0.005
    material: flipper_rubber
  right:
    pivot: [0.15, 0]
    rest_deg: 211.0
    up_deg: 160.0
    length: 0.064
    base_radius: 0.0115
    tip_radius: 0.005
    material: flipper_rubber
walls:
- name: outer_left
  points:
  - [-0.165, 0.686]
  - [-0.165, -0.205]
  thickness: 0.01
  material: wood
- name: outer_bottom
  points:
  - [-0.165, -0.205]
  - [0.359, -0.205]
  thickness: 0.01
  material: wood
- name: outer_right
  points:
  - [0.359, -0.205]
  - [0.359, 0.686]
  thickness: 0.01
  material: wood
- name: top_arc
  points:
  - [0.359, 0.686]
  - [0.354, 0.7371]
  - [0.3391, 0.7863]
  - [0.3148, 0.8316]
  - [0.2823, 0.8713]
  - [0.2426, 0.9038]
  - [0.1973, 0.9281]
  - [0.1481, 0.943]
  - [0.097, 0.948]
  - [0.0459, 0.943]
  - [-0.0033, 0.9281]
  - [-0.0486, 0.9038]
  - [-0.0883, 0.8713]
  - [-0.1208, 0.8316]
  - [-0.1451, 0.7863]
  - [-0.16, 0.7371]
  - [-0.165, 0.686]
  thickness: 0.01
  material: metal
- name: shooter_lane_wall
  points:
  - [0.309, -0.12]
  - [0.309, 0.57]
  thickness: 0.008
  material: wood
- name: orbit_deflector
  points:
  - [-0.16, 0.66]
  - [-0.112, 0.585]
  thickness: 0.01
  material: rubber
- name: divider_left
  points:
  - [-0.118, 0.3]
  - [-0.118, 0.1267]
  - [-0.1169, 0.1152]
  - [-0.1136, 0.1042]
  - [-0.1083, 0.094]
  - [-0.1012, 0.085]
  - [-0.0924, 0.0775]
  - [-0.016, 0.024]
  thickness: 0.008
  material: metal
- name: divider_right
  points:
  - [0.268, 0.3]
  - [0.268, 0.1267]
  - [0.2669, 0.1152]
  - [0.2636, 0.1042]
  - [0.2583, 0.094]
  - [0.2512, 0.085]
  - [0.2424, 0.0775]
  - [0.166, 0.024]
  thickness: 0.008
  material: metal
- name: inlane_guide_right
  points:
  - [0.224, 0.215]
  - [0.224, 0.3]
  thickness: 0.008
  material: metal
- name: inlane_guide_left
  points:
  - [-0.074, 0.215]
  - [-0.074, 0.3]
  thickness: 0.008
  material: metal
- name: apron_left
  points:
  - [-0.16, -0.11]
  - [-0.02, -0.11]
  thickness: 0.01
  material: wood
- name: apron_right
  points:
  - [0.165, -0.11]
  - [0.305, -0.11]
  thickness: 0.01
  material: wood
gates:
# The lane's top (its wall and this gate) sits 3 cm below ramp D's rail: a ball coming down
# the right orbit onto the gate rolls off it between the two. With the top at 0.60 m the gap
# was narrower than the ball, and the ball lay wedged on the gate for good.
- name: shooter_gate
  points:
  - [0.313, 0.57]
  - [0.354, 0.61]
  pass_deg: 90.0
  material: metal
slingshots:
- name: sling_left
  points:
  - [-0.074, 0.215]
  - [-0.074, 0.115]
  - [-0.028, 0.082]
  kick_edge: [0, 2]
  kick_speed: 2.2
  material: rubber
- name: sling_right
  points:
  - [0.224, 0.215]
  - [0.224, 0.115]
  - [0.178, 0.082]
  kick_edge: [0, 2]
  kick_speed: 2.2
  material: rubber
bumpers:
- name: bumper_1
  center: [0.035, 0.71]
  radius: 0.0275
  kick_speed: 0.8
  material: rubber
- name: bumper_2
  center: [0.135, 0.71]
  radius: 0.0275
  kick_speed: 0.8
  material: rubber
- name: bumper_3
  center: [0.085, 0.795]
  radius: 0.0275
  kick_speed: 0.8
  material: rubber
targets:
  A:
    kind: stand
    center: [0.25, 0.42]
    width: 0.02032
    facing_deg: -119.4275
    material: plastic
  B:
    kind: stand
    center: [0.105, 0.58]
    width: 0.02032
    facing_deg: -97.7652
    material: plastic
  C:
    kind: ramp_entrance
    center: [0.215, 0.66]
    width: 0.04572
    facing_deg: -106.3649
    material: metal
    returns_to: left.upper
  # D: the right ramp's entrance beside the shooter lane's top, well inside the left
  # flipper's reach from every start (at (-0.06, 0.74), left of bumper_1, ramp starts could
  # not reach it and the oracle hit it 20%); facing the left flipper (0.03, 0).
  D:
    kind: ramp_entrance
    center: [0.27, 0.62]
    width: 0.04572
    facing_deg: -111.1613
    material: metal
    returns_to: left.upper
ramps:
  left:
    flipper: left
    spread: 0.0015
    exit:
    - [-0.114, 0.285]
    - [-0.078, 0.285]
    drop_points:
      upper: [-0.096, 0.44]
      middle: [-0.096, 0.34]
      lower: [-0.096, 0.24]
    walls:
    - name: ramp_rail_outer
      points:
      - [-0.118, 0.3]
      - [-0.118, 0.47]
      thickness: 0.008
      material: metal
    - name: ramp_rail_inner
      points:
      - [-0.074, 0.3]
      - [-0.074, 0.47]
      thickness: 0.008
      material: metal
plunger:
  ball_rest: [0.3315, -0.06]
  lane_width: 0.041
  max_speed: 4.5
  pull_s: 1.0
drain:
  y: -0.075
starts:
  above_left_flipper: [0.035, 0.16]
  shooter_lane: [0.3315, -0.06]
  open_incline: [0.18, 0.52]
control_region:
  left:
  - [-0.03, 0.05]
  - [0.075, 0.0]
  - [0.075, -0.05]
  - [0.0, -0.03]
  - [-0.03, 0.0]
scoring:
  sling_left: 10
  sling_right: 10
  bumper_1: 100
  bumper_2: 100
  bumper_3: 100
  A: 1000
  B: 1000
  C: 2500
  D: 2500
rules:
  balls_per_game: 3
  ramp_transit_s: 1.0
