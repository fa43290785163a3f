"""Layer 3, the controllers: zero-dynamics regulator, flight planner and tracker, hop controller."""
