"""Computer vision on overhead frames: obstacle detection."""
