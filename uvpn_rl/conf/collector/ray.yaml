# TorchRL RayCollector: a local Ray instance (ray_address: null) or an existing cluster (ray_address: auto).
kind: ray
