"""Foundations every layer uses: checks, units, packed layouts, the kernel cache."""
