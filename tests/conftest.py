import os

import torch

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
torch.set_num_threads(1)  # as hcdqn's entry points do: two threads slow updates 20-60x when the other core is busy
