"""One control period: command to wheel setpoints (limits, target, ICM step, rho, desaturation)."""
