"""The tuner's client of the live node graph, by layer.

``parameters`` (the nodes' parameters through rclpy's AsyncParameterClient), ``recording``
(stamped samples through the CDR fast path), ``limits`` (abort limits), ``episode_run`` (a
running episode, several at once, gain rollback), ``actuator`` (the plant node or a real
driver in the actuator's place), ``client`` (:class:`GraphClient`: one graph
copy), ``evaluator`` (the tuner's live-graph evaluator and ``verify_gains``).
"""
