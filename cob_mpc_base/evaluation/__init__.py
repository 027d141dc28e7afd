"""Figures of a run, the scenarios they are measured on, and plots."""
