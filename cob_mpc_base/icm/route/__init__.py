"""The least-steering route: planner over the twist sphere and the MPC that follows it."""
