"""Training DQN and CE-DQN on batched worlds: the configuration (``config``), the loop
(``loop``) and its hooks: messages (``mailbox``), faults drawn per training episode
(``faults``) and the learning curve, recorded and on disk (``curves``)."""
