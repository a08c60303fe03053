"""Training DQN and CE-DQN on batched worlds: the configuration (``config``), the loop
(``loop``), faults drawn per training episode (``faults``) and the learning curve on disk
(``curves``)."""
