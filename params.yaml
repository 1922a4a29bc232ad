simulate:
  seed: 20261213
  playfields: [default, wide_body]
  games_per_playfield: 4
  max_game_seconds: 120
  decision_hz: 50

sim:
  dt: 0.001

# Model-free learning of thesis chapter 3 (stages rl_*). budget: small fits all RL stages in
# a few minutes of a 2-core CPU; thesis runs the thesis' own budgets (2e6 image samples,
# 5e5 feature samples, 50 evaluation games per save point, 1000 s long games).
rl:
  # Every agent is trained once per seed, the runs shared out over `workers` processes; a
  # finding the report states needs all seeds to agree (issue 22: three or more).
  seeds: [7, 8, 9]
  workers: 2
  budget: small
  playfield: default
  decision_hz: 50
  modular_decision_hz: 10  # section 3.6: cradling holds a flipper 0.2 s, 2 decisions at 10 Hz
  # true: section 3.6's agents are told the random target (its centre after the six
  # features). The thesis' six do not include it; at 1.5e5 samples per agent it did not
  # change the long games' picture (modular behind direct either way).
  modular_target_obs: false
  target: A
  incentive_c: 1.0
  # The ablation beyond the thesis: -holding_cost per decision while a still ball lies on a
  # raised bat, for every agent that can hold (features, cradle, shoot, direct), run beside
  # the thesis' setup (0). Chosen by `make holding-sweep` (reports/thesis-budget/holding_sweep.json):
  # the smallest cost at which the greedy direct agent keeps the ball still for at most
  # max_held_share of its long games.
  holding_cost: 0.1
  holding_sweep: {costs: [0.0, 0.01, 0.03, 0.1, 0.3], samples: 100000, seeds: [7, 8],
                  long_game_s: 300, max_held_share: 0.1}
  # The small budget (what `make repro` runs): every agent for each seed, and the features and
  # modular agents in both setups, in about the time one seed's runs took before.
  image: {samples: 1500, save_every: 500, eval_games: 5}
  features: {samples: 3000, save_every: 1000, eval_games: 10}
  modular: {samples: 2000, save_every: 500, eval_games: 5}
  long_game_s: 30
  long_game_points: 3
  # Section 3.6.2's long games at the thesis budget (`make thesis-budget`): 1000 s, at five
  # save points from early to late.
  thesis_long_games: {seconds: 1000, points: 5}
  # The headline evaluation, the Nature DQN's protocol: the save points' evaluation games and
  # the long games are played with this epsilon; the greedy ones stay beside them.
  eval_epsilon: 0.05

# Camera calibration from ChArUco views (stage calibrate). source: synthetic renders views of
# the board from synthetic_camera (a wide-angle 2048x1140 overhead camera) at random poses;
# a folder path calibrates from the photos in it instead.
calibrate:
  source: synthetic
  seed: 11
  views: 10
  board: {squares_x: 5, squares_y: 7, square_length: 0.04, marker_length: 0.02,
          dictionary: DICT_6X6_250, legacy: false}
  synthetic_camera: {width: 2048, height: 1140, fx: 1150.0, fy: 1150.0, cx: 1024.0, cy: 570.0,
                     distortion: [-0.30, 0.10, 0.0, 0.0, -0.015]}

# The loop profile (pipeline/profile.py LoopProfile): everything that shapes what the
# controller sees and does, for the simulator and a real machine alike. The collect, label,
# train and evaluate stages and every rig command read it from here; a trained controller
# bundle (datasets/models/*.npz) carries the profile it was trained under, and `rig control`
# and the evaluate stage drive it with that one.
# camera_hz 50: the thesis ran its whole loop at 50 Hz (a 20 ms frame period, section 5.2.3);
# the period must be a whole number of 1 ms physics steps. lead_frames 1: a decision on frame
# k fires at the sync edge of frame k + 1 plus its delay (Figure 5.6), and z_F of the labels
# comes from the frames up to k. hold_s: how long a flip holds the bat up. actuator_jitter_s:
# the simulated actuator's timing error, uniform in +-0.5 us (one firmware tick). A simulated
# shot keeps after_flip_s of track after the flip (the launch and its first hit) and ends after
# timeout_s otherwise.
loop:
  playfield: default
  camera_hz: 50
  lead_frames: 1
  hold_s: 0.3
  actuator_jitter_s: 5.0e-7
  after_flip_s: 0.4
  timeout_s: 4.0
  # Kalman, eqs 4.12-4.13: sigma_a 0.005 and gate 50 (not the generic 0.5 and 5): a stiff
  # filter that follows the ball from the inlane onto the bat without restarting gives a
  # smooth, consistent z_F (gate 5 restarted it there with no velocity).
  kalman: {sigma_a: 0.005, sigma_b: 0.0015, gate: 50.0}
  # kind: truth_noise (simulator truth + sigma_m per axis; the tracker's measured error on the
  # collect shots is ~0.5 mm) or tracker (the ball tracker of thesis Figure 4.9 on camera
  # pixels; on the simulator the synthetic camera of section camera and the background stage's
  # model). gi_compensation: the per-frame GI gain correction in front of the background model
  # (the model is then fitted on GI-normalised frames: background stage, `rig background`).
  # rim_bias: the chrome rim's outward centre offset, measured on `samples` rendered balls and
  # taken off the tracker's centres (correct: false leaves them). min_detection: a session in
  # which the tracker finds the ball in fewer of the frames with a ball in view says so loudly.
  perception:
    kind: truth_noise
    sigma_m: 0.0005
    gi_compensation: true
    rim_bias: {correct: true, samples: 3000, seed: 31, max_speed_mps: 4.0}
    min_detection: 0.9
    # The ball and flipper tracker (pipeline/vision/tracker.py TrackerParams; thesis Figure
    # 4.9). Areas are px^2, ranges are multiples of the expected ball (pi r^2, 2r) or bat zone.
    tracker:
      threshold: 200
      vote: 5
      kernel: 5
      min_blob_area: 12.0
      flipper_area: [0.5, 1.4]
      flipper_box: [0.7, 1.3]
      flipper_grow: 3
      search_diameters: 3.5
      search_speed_gain: 2.0
      search_stride: 4  # step 9a: the square at every 4th px, the ball then at full res around it
      acquire_stride: 8  # step 9b: the whole frame at every 8th px (a ball is ~3.5 cells in radius)
      # Step 9a for a ball tracked last frame: first a window around where its velocity puts it
      # (its radius x 1.1 + 0.05 x its travel, + the kernel), the square only when it is not
      # found there whole (cheaper per frame; reports/bench/vision.json has the timings).
      window_first: true
      window_margin: 0.1
      window_travel: 0.05
      ball_area: [0.55, 1.8]  # the ball's blob is ~0.9 (its mirrored rim reads as table); a
      # flashed lamp insert the size of a ball ~0.45 (0.4 let 3/4 of the false detections in)
      ball_box: [0.6, 1.6]
      mask_min_area: 40.0
      mask_ttl_frames: 250
      circle_fit: true  # step 10: centre of the circle the ball's outline follows (bitten rims)
      circle_tol: 0.1  # outline points within this x r of the circle count
      max_merged_frames: 10  # a ball touching a bat/bumper is found by its disc this many frames
      min_roundness: 0.55  # a new track's blob: 4 pi A / P^2 at least this (a lit arrow insert ~0.45)
      static_frames: 3  # a "ball" the whole-frame search found that stays put this long: masked
      static_shadow: 0.1  # ...unless this much of the ring around it is shadow (a ball at rest)
      # Step 9b's second look where no blob passed step 10 (pipeline/vision/disc.py): a real
      # chrome ball is part of its disc (its rim mirrors the table), glued to JPEG speckle, or a
      # streak at a phone's exposure; found by a disc of radius r at least disc_fill foreground
      # with the ring 1.25-2 r at most disc_ring, or a capsule as wide up to streak_diameters.
      disc_search: true
      disc_fill: 0.35
      disc_ring: 0.3
      disc_candidates: 6
      streak_diameters: 6.0
      disc_hull_roundness: 0.7  # a ball-sized blob that failed roundness: its hull this round
  # The launch phase starts swing_s after the flip once the ball is clearance (m) clear of the
  # raised bat, and ends at the first frame more than max_offset (m) off the launch line or
  # slower than min_speed (m/s); its Deming fit (delta = var(x errors) / var(y errors)) gives
  # beta1, beta0 (eq 5.5); fewer than min_points launch frames: no line. A shot hits when
  # |e_d| <= tolerance_in: 0.95 in for the stand targets A, B, 1.1 in for the ramp entrances
  # C, D (thesis 5.5.3).
  judging:
    flipper: left
    delta: 1.0
    swing_s: 0.03
    clearance: 0.004
    min_speed: 0.5
    max_offset: 0.006
    min_points: 3
    tolerance_in: {A: 0.95, B: 0.95, C: 1.1, D: 1.1}
  # The MPC's solver (eqs 5.9-5.13): sampling (samples N in one batched call) or secant.
  mpc: {solver: sampling, samples: 20}

# Rolling-shot collection (stage collect, thesis 5.1.2), through the rig's collection session
# with the loop of section loop. source: sim runs the shots on the simulator (the rendered
# camera or truth + noise, per loop.perception; the simulated or emulated actuator); sessions
# reads the folders `rig collect --record` wrote on a machine (listed in sessions, relative to
# the repository) into the same tables, refusing sessions of another loop or playfield. The
# flip is aimed at a distance along the left bat from its pivot, swept evenly over sweep_m (m)
# per start and split. A shot that never fires is retried (max_attempts).
collect:
  source: sim
  sessions: []
  seed: 20261214
  train_shots: 120
  validation_shots: 80
  starts: [ramp_upper, ramp_middle, ramp_lower, cradled]
  sweep_m: [0.0, 0.07]
  max_attempts: 3
  processes: 2
  record: true  # each shot's MCAP recording (rig recorder) in datasets/shots/recordings/<shot_id>
  record_image_every: 10  # perception tracker: every 10th frame's image (each ~0.33 MB)

# Synthetic overhead camera (pipeline/camera/synthetic.py, SyntheticCameraParams; every key
# is optional). overhead: the thesis' wide-angle camera above the lower playfield, ~0.019
# in/px at the image centre (pipeline/camera/overhead.py). Its frame rate is loop.camera_hz
# (exposure_s must fit in one frame period).
camera:
  width: 2048
  height: 1140
  exposure_s: 0.001
  clock_offset_s: 1000.0
  overhead: {in_per_px: 0.019, distance_m: 0.9, distortion: [-0.22, 0.06, 0.0, 0.0, -0.008],
             roll_deg: 0.0, tilt_deg: [0.0, 0.0]}
  noise_sigma: 2.0
  shake_px: 1.5
  shake_impact_mps: 1.2
  gi_amplitude: 0.12
  lamp_period_s: [0.3, 1.6]
  lamp_duty: [0.3, 0.7]
  shadow_strength: 0.55
  glare_strength: 70.0
  motion_blur: true
  art_seed: 0
  # What a real camera adds (pipeline/camera/realism.py): none (every effect off, the frames
  # above) or realistic (a phone over a machine: chrome mirror ball, 1/60 s exposure, shot and
  # read noise, rolling shutter, JPEG q75, 100 Hz GI flicker, warm white balance, game lights,
  # hands, busier art); a realism: mapping beside it overrides single knobs of the preset.
  preset: none

# Labels of the collected shots (stage label, thesis 5.1.2) are made with the loop profile
# (section loop): z_F from its Kalman filter at the flip, the launch segmented and fitted as
# loop.judging says; the stage has no section of its own.

# Principal components of the standardised z_F (stage pca, thesis 5.3.1: > 90% in two).
pca:
  components: 2
  standardise: true
  threshold: 0.9

# Hyper-parameter tuning (stage tune, thesis 5.3.1): seeded TPE over finite spaces
# (pipeline/models/tuning.py SPACES), n_jobs parallel trials, resumable journal storage.
# Small by default (about a minute here). Preset thesis: trials {mlp: 200, svr: 200,
# polynomial: 5}, mlp_epochs: 1500.
tune:
  seed: 5
  n_jobs: 2
  storage: datasets/tune/journal.log
  trials: {mlp: 20, svr: 60, polynomial: 5}
  mlp_epochs: 500

# Final predictors (stage train) with the tuned params on the train split; n_train: shots
# per start condition (as collect counts them), null uses every usable training shot;
# mlp_epochs: null keeps the tuned epochs.
train:
  seed: 3
  n_train: null
  mlp_epochs: null

# Closed-loop evaluation (stage evaluate, thesis 5.5) through the rig's control session, with
# the loop profile each controller bundle was trained under (datasets/models/*.npz; the
# judging of loop.judging). shots: per target per start of each trial (0 skips it):
# sac_vs_asac (MLP, SAC vs A-SAC, Fig 5.16), models (polynomial / SVR / MLP with A-SAC,
# Figs 5.17-5.19), oracle (the floor: true state, exact timing), train_size (the MLP refitted
# on train_sizes training shots per start condition, as collect counts them: 120 is the whole
# train split; the small sizes show where the hit rate stops saturating). oracle_step_m: ball travel between the oracle's coarse forks. sessions:
# folders of recorded `rig control --record` sessions to score beside the trials (the same
# judging; rows with trial "session").
evaluate:
  seed: 20261215
  targets: [A, B, C, D]
  starts: [ramp_middle, cradled]
  models: [polynomial, svr, mlp]
  shots: {sac_vs_asac: 20, models: 30, oracle: 10, train_size: 20}
  train_sizes: [5, 10, 20, 40, 120]
  oracle_step_m: 0.003
  processes: 2
  sessions: []

# Background models (stage background, thesis 4.2.2): N empty-table frames from the
# synthetic camera of section camera (its seed: the machine's lamp patterns), each frame's
# GI gain divided out when loop.perception.gi_compensation, then the K = 2 GMM of eq 4.3 (foreground beyond k_sigma;
# sigmas floored at min_sigma, MOG2's floor; background_ratio 0 is the thesis' one-component
# rule) and the eq 4.2 average as a peer.
background:
  seed: 21
  frames: 100
  k_sigma: 2.5
  min_sigma: 2.0
  background_ratio: 0.9
  averaging_threshold: 25.0
  # k_sigma raised (up to 2x) where a GMM of half the frames calls more than this share of
  # the other half foreground: a phone's compression and noise, which 25 frames' sigma
  # underestimates (the simulated camera's 100 frames: ~1-2%, k_sigma stays 2.5).
  max_empty_foreground: 0.03

# Tracking evaluation (stage tracking): duration_s of scripted play tracked by each method;
# MOG2 (OpenCV's, ~75 ms a 2048x1140 frame) tracks every mog2.every-th frame to keep the
# stage within make repro's ~2.5 min; learning_rate -1 is OpenCV's automatic rate. Our tracker
# is the loop's (loop.perception: its settings, GI compensation and rim-bias correction);
# kalman is this evaluation's own velocity filter (the generic one), not the loop's.
tracking:
  seed: 23
  duration_s: 120
  methods: [gmm, averaging, mog2]
  detect_px: 3.0
  in_per_px: 0.019
  mog2: {history: 500, var_threshold: 6.25, learning_rate: -1.0, prime_frames: 100, every: 20,
         threads: 2}
  kalman: {sigma_a: 0.5, sigma_b: 0.0015, gate: 5.0}
  # Domain randomisation (issue 26): sessions of seconds of play, each through a camera drawn
  # from camera.preset realistic's ranges (pipeline/camera/realism.py RANGES) with its own
  # background fitted on `empty` frames spread over empty_span_s; the tracker as the loop has it.
  # (10.3 s: 25 frames 0.412 s apart fall at other phases of a 100 or 120 Hz flicker.)
  randomised: {sessions: 6, seconds: 3.0, empty: 25, empty_span_s: 10.3}
  progress: true

# Learned ball detector (stage learned_tracker, issue 26): a TrackNet-style heatmap network
# over three consecutive frames downscaled to net.input_width x input_height, trained only on
# synthetic frames through randomised cameras (randomise: sizes, frame rate, exposure, noise,
# the chrome, GI, shake, lamps, zoom, roll, the print; realistic_share of the sessions also at
# the realistic camera preset, randomised), then scored beside the loop's tracker on
# held_out_sequences of other seeds and prints. A budget of ~5 CPU minutes on one core (threads).
learned_tracker:
  seed: 26
  net: {input_width: 256, input_height: 144, channels: [16, 32, 48], sigma_px: 1.5,
        threshold: 0.5}
  randomise: {sizes: [[854, 480], [1024, 570], [1280, 720], [2048, 1140]],
              size_weights: [3, 3, 2, 1], fps: [30, 50, 60], realistic_share: 0.7}
  sequences: 200
  per_camera: 4
  frames_per_sequence: 10
  held_out_sequences: 40
  steps: 2000
  batch: 24
  crop: 80
  lr: 0.003
  background_frames: 20
  threads: 1
  progress: true
