"""Evaluation: rendering with the learned guide (DESIGN.md section 7) and its comparisons."""
