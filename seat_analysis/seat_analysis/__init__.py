"""Replay analysis of recorded bags: extraction to arrays, metrics, timing, figures, report."""
