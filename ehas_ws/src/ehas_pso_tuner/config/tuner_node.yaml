# Parameters of the PSO tuner node (ehas_pso_tuner.tuner_node). Load with
#   python -m ehas_pso_tuner.tuner_node --ros-args --params-file ehas_ws/src/ehas_pso_tuner/config/tuner_node.yaml
# (or `ros2 run ehas_pso_tuner tuner_node --ros-args --params-file ...`). Every tuning setting is
# read-only: it defines the run and its checkpoint. Defaults are the paper's APSO (section 4.2).
# Settings and their reasons: docs/tuner.md; the node and its outputs: docs/demo.md. SI units.
/**:
  ros__parameters:
    # --- optimiser
    # 'apso' (accelerated PSO, the paper's) or 'pso' (standard PSO, eqs 30-32)
    algorithm: apso
    n_particles: 25
    # swarm evaluations including the first one (the paper: 500)
    n_iterations: 500
    # APSO: x <- (1 - beta) x + beta g* + alpha_t eps, alpha_t = alpha0 gamma^t
    beta: 0.5
    alpha0: 0.2
    gamma: 0.95
    # standard PSO only
    inertia: 0.7298
    cognitive: 1.49618
    social: 1.49618
    # search in 'log' (default: the gains span decades) or 'linear' space
    space: log
    # particles leaving the box: 'clip' or 'reflect'
    boundary: clip
    # search box [lower, upper]: one decade either side of the default gains (docs/tuner.md)
    error_gain_bounds: [200.0, 20000.0]        # KI [1/m]
    error_rate_gain_bounds: [1.0, 100.0]       # KP [s/m]
    output_gain_bounds: [0.05, 5.0]            # KU [V]
    # [KI, KP, KU] put into the first swarm and run through the graph first
    initial_gains: [2000.0, 10.0, 0.5]
    include_initial_gains: true
    seed: 0
    # --- fitness: ITAE (eq 37) of one episode per variant: leakage opening X0 [m] ...
    leakage_openings: [0.00235]
    # 'mean', 'worst' or 'cvar' over the variants
    aggregate: mean
    # weight of the command total variation [m s^2/V] (0: the paper's plain ITAE)
    variation_weight: 0.0
    # aggregate 'cvar': mean of the worst (1 - cvar_level) of the variants
    cvar_level: 0.9
    # 'itae' (the paper's) or 'relative_itae' (over the initial gains' ITAE on each variant)
    cost: itae
    # chattering constraint: an episode whose command total variation exceeds this many times
    # the initial gains' on the same variant is infeasible (0: off; else >= 1; docs/rig-tuning.md)
    chattering_limit: 0.0
    # the nominal plant as changes to Table 2, e.g. "valve_dynamics second_order; loop_delay
    # 1e-3" ('' = Table 2; the batch and dask evaluators)
    plant: ''
    # ... times the variants of an uncertainty set (docs/scale-out.md), e.g.
    # "leakage_opening uniform 8e-5 235e-5; mass uniform 18 180" ('' = the nominal plant)
    uncertainty: ''
    # also evaluate the nominal plant itself at each leakage opening (the corner a small
    # design misses: the ideal loop)
    include_nominal_plant: false
    # variants sampled from it: count, 'lhs' or 'sobol' (a power of 2), seed
    n_variants: 16
    variant_sampler: lhs
    variant_seed: 0
    # --- episode
    # 'excavator', 'identification' or the path of a .csv/.yaml duty cycle
    scenario: excavator
    # episode length [s]
    duration: 20.0
    # controller period [s] and plant RK4 substeps: must match the running graph
    control_period: 0.001
    n_substeps: 4
    # 'literal' (Table 1 as printed) or 'odd_symmetric'
    rule_table: literal
    # '' or the path of a .fis file whose rule table replaces rule_table (as the controller's
    # rules_file; evaluator graph: the controllers must run the same table)
    rules_file: ''
    # command saturation [V]
    output_limit: 10.0
    # episode abort threshold on the tracking error [m]
    error_limit: 0.1
    # --- evaluation and outputs
    # 'batch' (ROS-free episodes, numba-parallel), 'dask' (the same episodes on a Dask cluster)
    # or 'graph' (live nodes)
    evaluator: batch
    # evaluator 'dask': tcp://host:8786 of a running scheduler ('' = a LocalCluster here),
    # seconds to wait for it, episodes per task (0 = about 4 tasks per worker)
    scheduler_address: ''
    scheduler_timeout: 10.0
    chunk_rows: 0
    # stop episodes early once their particle cannot change the optimiser: the same swarms and
    # best gains, fewer control periods (batch and dask evaluators; docs/tuner.md)
    pruning: true
    # checkpoint.json, results.yaml, best_gains.yaml, verification.yaml, episodes/*.mcap
    output_dir: out/tuning
    # graph episodes recorded: 'initial_and_best' or 'all'
    record_episodes: initial_and_best
    # --- node
    # namespaces of the graph copies ('' = the root graph)
    graph_namespaces: ['']
    # re-run the best gains through the graph and compare with the batch ITAE
    verify_best: true
    # set the best gains on the live controller(s) at the end
    apply_best: false
    # continue from output_dir/checkpoint.json if it exists
    resume: true
    # seconds to wait for graph services and answers [s]
    graph_timeout: 30.0
