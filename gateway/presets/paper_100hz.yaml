# The paper preset at a 10 ms frame period (100 Hz): for the SocketCAN tests inside the VM,
# where code runs about 12x slower than here. Designs and thresholds are made for this period
# (a design made at 1 ms is refused: the model hash includes the frame period).
base: paper.yaml
frame_period: 0.01
