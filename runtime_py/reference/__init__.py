"""The Python controller: the C runtime's algorithm (EKF, feedback linearization
with LQR, the stuck-channel tests), the parity oracle of the C controller."""
