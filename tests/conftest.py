"""Suite-wide settings. The suite runs a worker per core (pytest-xdist), so each test process
uses one torch thread: two threads per worker would oversubscribe the cores, and an idle-spinning
thread pool slows a busy neighbour by an order of magnitude."""

import torch

torch.set_num_threads(1)
