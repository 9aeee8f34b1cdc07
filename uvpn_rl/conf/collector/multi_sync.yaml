# Spawned worker processes; one batch gathers every worker (MultiSyncCollector).
kind: multi_sync
