# GRED: goal-relabelled expert distillation of graph plans (Alg. 1); collects with the GRED policy.
name: gred                  # uvpn | gred: which learned policy collects the data
collect: learned            # learned (the algo's policy, in workers) | planner (plan following; collector=single)
encoder: mlp                # mlp (state) | conv | resnet18 (pixel observations)
hidden: 256                 # width of the MLP encoders
metric_dim: 32              # local-metric embedding size (cached per vertex)
latent_dim: 3               # value embedding size (2-3 for the paper's plots)
feature_dim: 128            # encoder features of the advantage / inverse / GRED heads
lr: 3.0e-4                  # Adam learning rate
batch_size: 256             # minibatch of every loss
metric_objective: regression # regression (L1 to the step + hinge) | contrastive
metric_steps: 150           # local-metric steps per iteration
value_steps: 400            # value distillation steps per iteration
uvpn_steps: 300             # advantage + inverse steps per iteration
inverse_steps: 150          # stand-alone inverse model steps per iteration
gred_steps: 400             # GRED steps per iteration (0: off)
gred_relabel: backward      # forward | backward
gred_paths: 16              # planned paths per GRED step (one student pair per path vertex)
gred_spacing: 1.0           # thin paths to vertices ~this far apart (local-metric units; 0: keep all)
beta: 1.0                   # inverse temperature of softmax(beta A)
advantage_clip: 5.0         # clip the advantage target
min_step_cost: 1.0          # A* uses max(V(o,o'), this): blocked moves are not free
explore_epsilon: 0.3        # uniform-action probability while collecting (after the first batch)
target_value: false         # soft-updated target value network in the UVPN loss
target_tau: 0.01            # its soft-update rate
