"""Metrics of step, sine and tracking responses and of the control effort (pure numpy)."""
