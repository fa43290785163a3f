"""Layer 2, the simulator: integration, events, mode switching, and the controller protocol it calls."""
