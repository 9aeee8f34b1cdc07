# In-process collection (torchrl Collector): no worker processes; the policy may hold live state (the graph).
kind: single
