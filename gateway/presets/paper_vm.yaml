# The paper preset at an 80 ms frame period (12.5 Hz): for the SocketCAN tests inside the VM,
# where qemu's software emulation runs this code about 40x slower than the host (measured:
# 4 ms per gateway cycle against 0.1 ms) and seven node processes share two emulated CPUs.
# The references (5 Hz, 2 Hz) stay below its 6.25 Hz Nyquist frequency. Designs and thresholds
# are made for this period (a design made at 1 ms is refused: the model hash includes it).
base: paper.yaml
frame_period: 0.08
