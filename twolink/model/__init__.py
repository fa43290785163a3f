"""Layer 1, the model: parameters, kinematics, dynamics, contact modes and the impact map (closed-form numpy)."""
