"""Synthetic PPSSA tasks with exact values (``task="synthetic"``)."""
