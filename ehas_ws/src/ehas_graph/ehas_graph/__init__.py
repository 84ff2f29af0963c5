"""Contract and node runtime of the EHA node graph, shared by plant, controller and load profile.

``contract`` (names, QoS table, episode status), ``stamps`` (integer-nanosecond time,
:class:`~ehas_graph.stamps.StampBuffer`) and ``messages`` (the CDR fast path of the lockstep
messages) import no rclpy; ``parameters`` and ``runtime`` (the events executor and
``run_node``) import it when they are called. The nodes depend on this package and not on
each other (docs/architecture.md).
"""
