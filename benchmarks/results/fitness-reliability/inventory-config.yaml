domain: inventory
env_kwargs: {}
algo: aac
total_steps: 8000
population: 20
epoch_steps: 100
batch_size: 128
eval_episodes: 10
common_eval_seeds: true
warmup_steps: 2000
reward_scale: 1.0
k_max: 5
buffer_size: 2000000
hidden: 256
actor_lr: 0.0003
critic_lr: 0.0003
alpha_lr: 0.0001
init_alpha: 0.1
sr_anchor: step
target_tau: null
target_delay: 2
elite_fraction: 0.2
search_space:
  c:
    max: 4.0
  a:
    max: 2.0
fixed_hparams: {}
evolve: true
k_schedule: evolved
critic_schedule: fixed
loss_ratio_start: 0.7
loss_ratio_end: 0.9
max_critic_updates: 20
eval_all_k: false
device: auto
precision: bf16
seed: 0
checkpoint_every: 1
checkpoint_seconds: 600.0
runs_root: runs
run_dir: crn/inventory
# unanchored, as trained: written before `aac train` anchored these domains by default
anchor: none
