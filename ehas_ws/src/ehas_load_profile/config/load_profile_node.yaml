# Parameters of the load profile node (ehas_load_profile.load_profile_node). Load with
#   --ros-args --params-file ehas_ws/src/ehas_load_profile/config/load_profile_node.yaml
# The excavator scenario and its fields: docs/scenario.md. SI units.
/**:
  ros__parameters:
    # 'sim' (default): samples ahead on the plant's episode grid; 'realtime': wall timer. Read-only.
    time_mode: sim
    use_sim_time: true
    # 'excavator', 'identification' (steps and a chirp that excite the plant for identification,
    # docs/identification.md) or a path to a .csv/.yaml duty cycle (time [s], load [N], optional
    # reference [m])
    scenario: excavator
    # --- excavator dig cycle (also the stroke and default reference of a file scenario; the
    # identification scenario takes duration, stroke_length and end_stop_margin)
    duration: 20.0
    stroke_length: 0.3
    end_stop_margin: 0.02
    retracted_position: 0.05
    extended_position: 0.15
    extend_start_time: 1.0
    extend_end_time: 8.0
    retract_start_time: 12.0
    retract_end_time: 18.0
    base_load: 0.0
    peak_load: 500.0
    load_rise_start_time: 2.0
    peak_load_time: 8.0
    load_fall_end_time: 14.0
    # realtime mode: publishing rate [Hz], read-only
    control_rate: 1000.0
    # sim mode: samples published ahead of the latest /clock [control periods], 2..250, read-only;
    # keep it well above the plant's clock_decimation
    lookahead_steps: 200
