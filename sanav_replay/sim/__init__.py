"""The simulator: robot motion and the overhead camera (stand-ins for the real robot)."""
