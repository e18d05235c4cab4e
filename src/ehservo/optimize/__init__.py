"""Optimizers (GWO) and controller tuning by closed-loop simulation."""
