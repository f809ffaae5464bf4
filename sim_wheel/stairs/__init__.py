"""The robot on the stairs: geometry, wheel-stair contact, MuJoCo model, coupled plant."""
