"""
The least-steering route of the ICM and the MPC that follows it (controller ``mpc_route``).

- ``metric``: extended (phi, theta) coordinates over the poles and the steering-cost metric.
- ``grid``: the grid over the extended twist space and its all-pairs table of costs.
- ``planner``: ``RoutePlanner`` (routes and route costs between two ICMs) and ``Route``.
- ``speed``: the speed profile along a route and the horizon reference read from it.
- ``replan``: replans while the ICM moves: the lead along its motion, the hysteresis.
- ``follower``: ``RouteMpc``, the MPC with the route as its reference.
"""
