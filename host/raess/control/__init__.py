"""The real-time control loop (paper 1 Sections III-IV): modes, safety precedence, servo commands."""
