# The six-actuator system (six.yaml) at an 80 ms frame period (12.5 Hz): for the run over CAN FD
# on vcan0 inside the VM (tests/runtime/test_vcan.py), where code runs about 40x slower than on
# the host. The references (5 Hz, 2 Hz) stay below its 6.25 Hz Nyquist frequency.
base: six.yaml
frame_period: 0.08
