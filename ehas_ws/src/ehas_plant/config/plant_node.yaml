# Parameters of the plant node (ehas_plant.plant_node). Load with
#   --ros-args --params-file ehas_ws/src/ehas_plant/config/plant_node.yaml
# Physical parameters: Table 2 of the paper plus the modelling choices of docs/model.md;
# each is described (unit, range, read-only) by describe_parameters. SI units.
/**:
  ros__parameters:
    # 'sim' (default): owns time, publishes /clock, lockstep with the controller;
    # 'realtime': integrates on the wall clock. Read-only.
    time_mode: sim
    # The plant is the clock in sim mode, so it never runs on sim time itself.
    use_sim_time: false
    # supply pressure P_S [Pa]
    supply_pressure: 7000000.0
    # return (tank) pressure P_R [Pa]
    return_pressure: 0.0
    # piston (ram) area A_p, equal on both sides [m^2], read-only
    piston_area: 0.00297
    # total piston stroke L; position runs from 0 to L [m], read-only
    stroke: 0.3
    # oil volume per chamber at zero chamber length (lines, valve ports, end caps) [m^3], read-only
    dead_volume: 0.0001
    # total moving mass of piston and load m [kg]
    mass: 18.0
    # effective bulk modulus beta_e [Pa]
    bulk_modulus: 1000000000.0
    # fluid mass density rho [kg/m^3]
    fluid_density: 850.0
    # orifice discharge coefficient C_d
    discharge_coefficient: 0.6
    # spool valve area gradient W [m]
    area_gradient: 0.02
    # orifice flow gain K of eqs 21-27; 0 uses C_d*W*sqrt(2/rho) (Table 2 K_f = 1.42e-5 taken literally caps the piston at about 1.4 mm/s) [m^2/(s*sqrt(Pa))]
    flow_gain: 0.0
    # cross-piston leakage coefficient C_t [m^3/(s*Pa)]
    total_leakage_coefficient: 2.0e-14
    # servo valve spool position gain k_v [m/V]
    valve_gain: 1.27e-05
    # valve command saturation |u| <= u_max [V]
    max_command_voltage: 10.0
    # equivalent null leakage opening X_0 [m]
    leakage_opening: 8.0e-05
    # leakage coefficient k_f (all four k of eqs 22-26)
    leakage_coefficient: 0.3
    # static (breakaway) friction F_s [N]
    static_friction: 300.0
    # Coulomb friction F_c [N]
    coulomb_friction: 230.0
    # LuGre bristle stiffness sigma_0 (0 removes the bristle force) [N/m]
    bristle_stiffness: 1400000.0
    # LuGre bristle damping sigma_1 [N*s/m]
    bristle_damping: 340.0
    # viscous friction sigma_2 [N*s/m]
    viscous_friction: 70.0
    # Stribeck velocity v_s [m/s]
    stribeck_velocity: 0.05
    # orifice pressure drop below which the flow is laminar-regularised [Pa]
    laminar_transition_pressure: 100000.0
    # end-stop contact stiffness [N/m]
    end_stop_stiffness: 100000000.0
    # end-stop contact damping [N*s/m]
    end_stop_damping: 40000.0
    # spool model: 'static' X_v = k_v u (eq 12), 'first_order' (eq 9) or 'second_order' (eq 10), read-only
    valve_dynamics: static
    # spool time constant tau_v (first_order) [s]
    valve_time_constant: 0.0016
    # spool natural frequency omega_v (second_order) [rad/s]
    valve_natural_frequency: 628.0
    # spool damping ratio DR_v (second_order)
    valve_damping_ratio: 0.7
    # transport delay from the sample a command is computed from to the valve (sampling, computation, bus, driver), rounded to the substep control_period / n_substeps; 0 is the paper's ideal loop [s]. Sim mode only (realtime mode measures its own latency); applies at the next reset.
    loop_delay: 0.0
    # fixed-step integrator of each substep: 'rk4' (classical Runge-Kutta, validated in docs/model.md) or 'euler' (explicit Euler, for reproducing coarse fixed-step simulations)
    integrator: rk4
    # --- how the node runs the model
    # control period T [s], read-only
    control_period: 0.001
    # RK4 substeps per control period, read-only
    n_substeps: 4
    # reset position [m] (the default scenario starts at 0.05 m)
    initial_position: 0.05
    # episode length [s]
    episode_duration: 20.0
    # actuator/diagnostics every N steps (0: never)
    diagnostics_decimation: 10
    # sim mode: /clock every N steps (and at episode start/end); the load profile refills its
    # window on /clock, so keep N below its lookahead_steps
    clock_decimation: 50
    # sim mode: wall seconds to wait for a matching command/load
    lockstep_timeout: 5.0
    # sim mode: wall seconds without the current step's command after which the plant sends
    # that step's state again (lost or late; the lockstep readers are best effort)
    state_retransmit_interval: 0.1
    # realtime mode, read-only: SCHED_FIFO priority 1..99 of the process where permitted
    # (0: normal scheduling) and mlockall; without the permission the node logs one warning
    # saying how to grant it and runs normally; the log and /diagnostics name the policy it got
    # (docs/interfaces.md, "Realtime mode timers"). 0 for the simulated plant: at 50 beside the
    # controller's 50 the realtime ITAE was 2.2-2.6 times worse
    realtime_priority: 0
    lock_memory: false
