# The paper preset at a 40 ms frame period (25 Hz): for the SocketCAN tests inside the VM,
# where qemu's software emulation runs this code about 40x slower than the host (measured:
# 4 ms per gateway cycle against 0.1 ms). Designs and thresholds are made for this period (a
# design made at 1 ms is refused: the model hash includes the frame period).
base: paper.yaml
frame_period: 0.04
