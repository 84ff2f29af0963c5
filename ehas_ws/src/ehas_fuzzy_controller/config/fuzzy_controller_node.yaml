# Parameters of the fuzzy PI controller node (ehas_fuzzy_controller.controller_node). Load with
#   --ros-args --params-file ehas_ws/src/ehas_fuzzy_controller/config/fuzzy_controller_node.yaml
# Safety behaviour: docs/driver.md. SI units.
/**:
  ros__parameters:
    # 'sim' (default): lockstep with the plant on sim time; 'realtime': own wall timer. Read-only.
    time_mode: sim
    # Sim mode needs sim time (the node switches it on itself if this says false).
    use_sim_time: true
    # The project's default gains, ehas_fuzzy_controller.control_law.DEFAULT_GAINS (chosen on the
    # plant, docs/results.md; a test keeps them equal); the PSO tuner (ehas_pso_tuner) tunes them.
    # KI [1/m]: E = KI * e
    error_gain: 2000.0
    # KP [s/m]: dE = KP * de/dt
    error_rate_gain: 10.0
    # KU [V]: command increment per period for dU = 1
    output_gain: 0.5
    # command saturation |u| <= output_limit [V]
    output_limit: 10.0
    # control rate [Hz], read-only; must match the plant's 1 / control_period in sim mode
    control_rate: 1000.0
    # 'literal' (Table 1 as printed) or 'odd_symmetric' (ehas_fuzzy_controller.fis.RULE_TABLES)
    rule_table: literal
    # '' (default): the rule_table above. Else the path of a .fis file (MATLAB, Octave or
    # fuzzylite; `scripts/fis export` writes one) whose 7x7 rule table replaces it (rule_table
    # must then stay literal). Read-only: read once at start-up; a file that cannot be read or
    # does not fit the 7x7 controller stops the node with one line (docs/controller.md, 4).
    rules_file: ''
    # stroke limits [m]: the reference is clamped to them
    min_position: 0.0
    max_position: 0.3
    # feedback further than this outside the stroke limits gives 0 V [m]
    position_tolerance: 0.005
    # realtime mode watchdog: no fresh feedback for this long disarms (0 V) [s]
    feedback_timeout: 0.05
    # realtime mode: on arming, the reference moves from the measured position to the scenario
    # at this speed [m/s] (bumpless start, docs/driver.md)
    arming_ramp_rate: 0.01
    # realtime mode, read-only: SCHED_FIFO priority 1..99 of the process where permitted
    # (0: normal scheduling) and mlockall; without the permission the node logs one warning
    # saying how to grant it and runs normally; the log and /diagnostics name the policy it got
    # (docs/interfaces.md, "Realtime mode timers")
    realtime_priority: 50
    lock_memory: false
