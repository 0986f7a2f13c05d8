"""The train_q stage: the Q-network, pre-trained deterministically and fine-tuned with
Algorithm 1, then judged on the test split (paper sections 5 and 6; DESIGN.md section 6).

- ``environment``: the adaptive sampler on a crop, rewards and two-step targets from the
  R-network against the GT;
- ``examples``: states and their exhaustively evaluated blocks (pre-training, held-out);
- ``train``: the deterministic pre-training and the stochastic fine-tuning (Algorithm 1);
- ``evaluate``: how well the Q-values rank the actions, and the partitions of Fig. 10;
- ``report``: learning curves, tables and partition pictures;
- ``stage``: the stage's task and what it publishes.
"""

Q_WEIGHTS = "q.safetensors"
PRETRAINED = "q-pretrained.safetensors"
METRICS = "metrics.json"
