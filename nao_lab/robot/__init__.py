"""Robot backends behind one interface: the kinematic mock, MuJoCo physics and NAOqi."""
