"""The model-predictive controller of the ICM state."""
