# Spawned worker processes; each batch comes from whichever worker is ready (MultiAsyncCollector).
kind: multi_async
frames_per_batch: 800   # frames per batch of one worker
