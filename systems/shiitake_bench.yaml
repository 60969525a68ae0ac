# The default collaborative workcell: one operator and a Franka Panda picking shiitake from
# the same grow shelf. Every key is a field of hrc_planner.sim.scenario.Scenario; keys left out
# keep their defaults. Scenarios below reuse blocks through YAML anchors.

.defaults: &defaults
  random_seed: 0
  simulation_duration: 60.0
  plant_config:
    # 2 ms: the control package's trials also hold at 3-4 ms, the closed loop's grip does not
    # (bench/physics_step.py).
    time_step: 0.002
    discrete_contact_approximation: sap
    contact_model: hydroelastic_with_fallback
  robot: &robot
    base_xyz: [0.75, -0.50, 0.75]
    base_yaw_deg: 90.0
    zone_x_min: 0.45
  shelf:
    board_heights: [0.80, 1.30]
    bag_front_y: -0.04
    bags_per_board: 6
  mushrooms:
    count: 14
    seed: 0
  crate:
    xyz: [1.20, -0.45, 0.55]
  operator: &operator
    enabled: true
    preset: medium
    seed: 1
    stand_xyz: [0.05, -0.50, 0.0]
    x_range: [-0.45, 0.15]
    zone_x_max: 0.55
    crate: {xyz: [-0.55, -0.45, 0.55]}
    observe_rate_hz: 25.0
    noise_std: 0.005
  # An RGB-D camera under the robot's side of the shelf, looking at the bags so the stipes
  # show under the caps (renders only when the learned grasp detector asks for images).
  camera:
    name: bag_camera
    width: 640
    height: 480
    fps: 5.0
    focal: {y: 520.0}
    rgb: true
    depth: true
    z_near: 0.1
    z_far: 2.0
    X_PB:
      translation: [0.55, -0.55, 0.85]
      rotation: !Rpy {deg: [-105.0, 0.0, 0.0]}
  predictor:
    kind: constant_velocity
    rate_hz: 25.0
    frame_dt: 0.04
    history: 10
    horizon: 25
  grasp:
    kind: oracle
  planner: &planner
    mode: independent
    # The path layer's collision checks on both cores (the same paths as on one): 60 s of
    # default at a real-time factor of 1.09 (median of 3) against 1.01 on one (bench/simulate.py).
    collision_threads: 2
    rate_hz: 10.0
    knots: 8
    horizon_s: 0.8
    d_safe: 0.12
    d_stop: 0.06
  controller:
    grip_force_limit_n: 30.0

# The operator of the zoned scenarios behaves as a person beside a robot (as in shared_shelf
# below): the robot's gripper or arm within 0.25 m of the way to the mushroom it is heading for
# makes it hesitate, or switch to another one, after a reaction time. Not in co_picking and
# handover, where the hand and the gripper meet by design.
default:
  <<: *defaults
  operator: &operator_beside_robot
    <<: *operator
    hesitation_distance: 0.25

no_operator:
  <<: *defaults
  operator:
    enabled: false

# The learned GR-ConvNet detector reads the bag camera in place of the oracle's grasps. The
# camera sits low in front of the robot's pedestal, looking up at the robot's half of the shelf
# (the stipes show under the caps, and the arm at home hides little); the network reads the
# whole frame, where stipes 0.25-0.8 m away appear at about its training scale (focal 520 px),
# each pixel normalised over the training crop's size around it. The frame, 832 x 752 px with
# its principal point left of and above the centre, takes in both boards of the robot's half
# (x 0.45-0.9 m): a 640 x 480 frame at the same focal showed the upper bags but cut off the
# lower ones (the nearest, 0.25-0.35 m away, fall below and left of it). Its
# grasps are matched to the shelf's stipes by position (hrc_planner.grasp.matching), moved into
# the grip band along the stipe, and offered turned about the stipe from the network's approach
# and then from straight below (the one view shows the jaws' angle, not the roll; some of these
# stipes are reached between their neighbours only from below).
learned_grasps:
  <<: *defaults
  operator: *operator_beside_robot
  camera:
    name: bag_camera
    width: 832
    height: 752
    fps: 5.0
    focal: {y: 520.0}
    center_x: 570.0
    center_y: 240.0
    rgb: true
    depth: true
    z_near: 0.1
    z_far: 2.5
    X_PB:
      translation: [0.75, -0.38, 0.90]
      rotation: !Rpy {deg: [-42.4, 0.0, 0.0]}
  grasp:
    kind: grconvnet
    rate_hz: 2.0
    weights: package://hrc_planner/weights/grconvnet_rgbd
    full_frame: true
    grip_band: [0.45, 0.8]
    rolls_deg: [0.0, -45.0, 45.0, -90.0, 90.0]
    roll_reference: both

# The operator's reaches follow real arm extensions from the CMU mocap clips (speed profile,
# path and timing), read from ../shared/data/cmu_mocap_convseq2seq (or operator.mocap_root).
real_operator_motion:
  <<: *defaults
  operator:
    <<: *operator_beside_robot
    arm_motion: cmu

# The robot goes for the mushroom the operator's hand is heading for, arrives at its grasp on
# the side away from the hand when the hand does, and holds the stipe while the operator twists
# the cap off. The robot works the whole shelf (it meets the operator's hand on the operator's
# side); the operator shares its target with the robot (it is not told to leave it) and, with
# the cap gripped, waits up to 3 s for the robot's jaws before it twists
# (hrc_planner.skeleton.picking.PickingOperator, "Co-picking").
co_picking:
  <<: *defaults
  robot:
    <<: *robot
    zone_x_min: null
  operator:
    <<: *operator
    sees_robot_target: false
    partner_wait_s: 3.0
    grip: cap
    zone_x_min: 0.2
    zone_x_max: 0.6
  planner:
    <<: *planner
    mode: co_picking
    hand_allowance: 0.01
    intent: {min_hand_speed: 0.2}

# The robot meets the operator's resting hand to take a picked mushroom to its crate.
handover:
  <<: *defaults
  planner:
    <<: *planner
    mode: handover

# Both work the whole shelf, and the operator is told nothing of the robot's target. The robot
# picks wherever it reaches (x >= about 0), the operator wherever it reaches from its walking
# range (the default's, x <= 0.15) while keeping ISO 13854's 120 mm arm gap from the robot's
# fixed links: caps at x <= 0.6 (leaning out to x = 0.7 its torso comes within 9-11 cm of the
# robot's shoulder; tests/test_sim_shared_shelf.py). It picks by its own preference: the
# nearest, varied by a seeded draw of 0.3 m of walking cost (so it also goes for mushrooms
# toward the robot's side before its own are gone), and behaves as a person beside a robot: the
# robot's gripper or arm within 0.25 m of the way to the mushroom it is heading for makes it
# hesitate, or switch to another one, after a reaction time
# (hrc_planner.skeleton.picking.PickingOperator, "Near the robot"). Where the robot does not foresee the operator, a conflict costs both of them time.
shared_shelf:
  <<: *defaults
  robot:
    <<: *robot
    zone_x_min: null
  operator:
    <<: *operator
    zone_x_max: 0.6
    choice_temperature: 0.3
    sees_robot_target: false
    hesitation_distance: 0.25
    reaction_time_s: 0.35
    reaction_time_sigma: 0.25
    switch_probability: 0.5
    hesitation_max_s: 2.0
