"""Controllers of the ICM state in the twist sphere: the protocol, potentials, PF, MPC, route."""
