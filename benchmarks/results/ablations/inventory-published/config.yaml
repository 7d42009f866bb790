hidden: 256
actor_lr: 0.0003
critic_lr: 0.0003
alpha_lr: 0.0001
init_alpha: 0.1
sr_anchor: none
log_std_bound: tanh
weight_init: orthogonal
alpha_grad: alpha
target_tau: null
target_delay: 2
member_chunk: null
chunk_bytes: 4194304
device: auto
precision: bf16
cuda_graphs: true
domain: inventory
env_kwargs: {}
algo: aac
total_steps: 50000
population: 20
epoch_steps: 500
batch_size: 128
eval_episodes: 10
common_eval_seeds: true
warmup_steps: 10000
reward_scale: 1.0
k_max: 5
buffer_size: 2000000
elite_fraction: 0.2
search_space:
  a:
    delta: 3.0
  c:
    delta: 6.0
  k:
    delta: 3.0
fixed_hparams: {}
evolve: true
k_schedule: evolved
critic_schedule: fixed
loss_ratio_start: 0.7
loss_ratio_end: 0.9
max_critic_updates: 20
eval_all_k: false
threads: 2
seed: 0
checkpoint_every: 1
init_from: null
time_budget: null
checkpoint_seconds: 300.0
runs_root: runs
run_dir: runs/ablations/inventory-published
ray: {}
# unanchored, as trained: written before `aac train` anchored these domains by default
anchor: none
