# Long motion runs, in order (bench/motion_queue.py reads this file again before each entry).
# Budgets in epochs of the 11,755 CMU training windows: 367 steps of 32 per epoch, one
# validation evaluation per epoch (validation split: the first file of each action). One core:
# an ASTGCN epoch (32 x 4) takes about 75-90 CPU s, siMLPe and STSGCN less.
#
# Start or resume everything (skips what is finished):
#   OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 nohup .venv/bin/python bench/motion_queue.py > runs/motion/queue.log 2>&1 &
# State:  .venv/bin/python bench/motion_queue.py --list
long: &long  # the main run's practices and budget (60 epochs, early stop after 15 flat epochs)
  optim: {lr: 0.002, batch_size: 32, steps: 22020, warmup_steps: 300, final_lr_ratio: 0.02, weight_decay: 1.0e-5}
  augment: {mirror: 0.5, rotate_deg: 0.0}
  loss: {velocity: 1.0, bone: 0.0}
  checkpoint_every: 367
  eval_every: 367
  keep_best: true
  patience: 15
  max_minutes: null
short: &short  # the ablation budget: 15 epochs, same schedule shape
  optim: {lr: 0.002, batch_size: 32, steps: 5505, warmup_steps: 300, final_lr_ratio: 0.02, weight_decay: 1.0e-5}
  checkpoint_every: 367
  eval_every: 367
  keep_best: true
  patience: null
  max_minutes: null
seeds: &seeds  # repeated runs: 10 epochs each (a shorter budget than the shipped models' 60)
  optim: {lr: 0.002, batch_size: 32, steps: 3670, warmup_steps: 300, final_lr_ratio: 0.02, weight_decay: 1.0e-5}
  augment: {mirror: 0.5, rotate_deg: 0.0}
  loss: {velocity: 1.0, bone: 0.0}
  checkpoint_every: 367
  eval_every: 367
  keep_best: true
  patience: null
  max_minutes: null
astgcn: &astgcn hrc_planner/motion/configs/cmu_astgcn_long.yaml
runs:
  # 1. the main run: practices that plausibly help, 60 epochs
  - name: astgcn_cmu_long
    config: *astgcn
  # 2. the baselines with the same budget and practices
  - name: simlpe_cmu_long
    config: hrc_planner/motion/configs/cmu_simlpe.yaml
    set: {<<: *long, out_dir: runs/motion/simlpe_cmu_long}
  - name: stsgcn_cmu_long
    config: hrc_planner/motion/configs/cmu_stsgcn.yaml
    set: {<<: *long, out_dir: runs/motion/stsgcn_cmu_long}
  # 3. ablation rows, 15 epochs each (bench/motion.py prints runs/motion/ablation/*)
  - name: abl_full           # mirror + velocity: the main run's practices
    config: *astgcn
    set: {<<: *short, out_dir: runs/motion/ablation/full}
  - name: abl_full_relscale10  # displacement inputs x - x_last scaled by 10 (faster early, see README)
    config: *astgcn
    set: {<<: *short, model_config: {channels: 32, layers: 4, dropout: 0.1, reduce_dim: 8, temporal_kernel: 3, relative_scale: 10.0}, out_dir: runs/motion/ablation/full_relscale10}
  - name: abl_plain          # cosine schedule only: no mirroring, no velocity term
    config: *astgcn
    set: {<<: *short, augment: {mirror: 0.0}, loss: {velocity: 0.0}, out_dir: runs/motion/ablation/plain}
  - name: abl_mirror
    config: *astgcn
    set: {<<: *short, augment: {mirror: 0.5}, loss: {velocity: 0.0}, out_dir: runs/motion/ablation/mirror}
  - name: abl_velocity
    config: *astgcn
    set: {<<: *short, augment: {mirror: 0.0}, loss: {velocity: 1.0}, out_dir: runs/motion/ablation/velocity}
  - name: abl_full_rotate
    config: *astgcn
    set: {<<: *short, augment: {mirror: 0.5, rotate_deg: 15.0}, out_dir: runs/motion/ablation/full_rotate}
  - name: abl_full_bone
    config: *astgcn
    set: {<<: *short, loss: {velocity: 1.0, bone: 0.5}, out_dir: runs/motion/ablation/full_bone}
  - name: abl_full_dct
    config: *astgcn
    set: {<<: *short, model_config: {channels: 32, layers: 4, dropout: 0.1, reduce_dim: 8, temporal_kernel: 3, output_dct: 10}, out_dir: runs/motion/ablation/full_dct}
  - name: abl_full_skip        # + a linear map over time of the input displacements (ASTGCNConfig.linear_skip)
    config: *astgcn
    set: {<<: *short, model_config: {channels: 32, layers: 4, dropout: 0.1, reduce_dim: 8, temporal_kernel: 3, linear_skip: true}, out_dir: runs/motion/ablation/full_skip}
  - name: abl_full_constant_lr
    config: *astgcn
    set: {<<: *short, optim: {lr: 0.002, batch_size: 32, steps: 5505, warmup_steps: 0, final_lr_ratio: 1.0, weight_decay: 1.0e-5}, out_dir: runs/motion/ablation/full_constant_lr}
  # 4. the CSO study: CSO vs TPE vs random, 30 evaluations of 300 steps each, top 3 promoted to 1,200 steps
  - name: study
    command: OMP_NUM_THREADS=1 .venv/bin/python bench/motion_study.py --out runs/motion/study --budget 30 --steps 300 --promote 3 --promote-steps 1200 > runs/motion/study.md
    done_file: runs/motion/study/summary.json
  # 3b. the remaining ablation rows, after the study
  - name: abl_full_no_occlusion
    config: *astgcn
    set: {<<: *short, mask_prob: 0.0, out_dir: runs/motion/ablation/full_no_occlusion}
  - name: abl_full_batch64   # cheaper per window? same epochs at batch 64
    config: *astgcn
    set: {<<: *short, optim: {lr: 0.003, batch_size: 64, steps: 2760, warmup_steps: 150, final_lr_ratio: 0.02, weight_decay: 1.0e-5}, checkpoint_every: 184, eval_every: 184, out_dir: runs/motion/ablation/full_batch64}
  # 5. repeated runs: 5 seeds of the shipped ASTGCN and of the strongest baseline, 10 epochs
  - {name: seed_astgcn_0, config: *astgcn, set: {<<: *seeds, seed: 0, out_dir: runs/motion/seeds/astgcn_cmu/s0}}
  - {name: seed_simlpe_0, config: hrc_planner/motion/configs/cmu_simlpe.yaml, set: {<<: *seeds, seed: 0, out_dir: runs/motion/seeds/simlpe_cmu/s0}}
  - {name: seed_astgcn_1, config: *astgcn, set: {<<: *seeds, seed: 1, out_dir: runs/motion/seeds/astgcn_cmu/s1}}
  - {name: seed_simlpe_1, config: hrc_planner/motion/configs/cmu_simlpe.yaml, set: {<<: *seeds, seed: 1, out_dir: runs/motion/seeds/simlpe_cmu/s1}}
  - {name: seed_astgcn_2, config: *astgcn, set: {<<: *seeds, seed: 2, out_dir: runs/motion/seeds/astgcn_cmu/s2}}
  - {name: seed_simlpe_2, config: hrc_planner/motion/configs/cmu_simlpe.yaml, set: {<<: *seeds, seed: 2, out_dir: runs/motion/seeds/simlpe_cmu/s2}}
  - {name: seed_astgcn_3, config: *astgcn, set: {<<: *seeds, seed: 3, out_dir: runs/motion/seeds/astgcn_cmu/s3}}
  - {name: seed_simlpe_3, config: hrc_planner/motion/configs/cmu_simlpe.yaml, set: {<<: *seeds, seed: 3, out_dir: runs/motion/seeds/simlpe_cmu/s3}}
  - {name: seed_astgcn_4, config: *astgcn, set: {<<: *seeds, seed: 4, out_dir: runs/motion/seeds/astgcn_cmu/s4}}
  - {name: seed_simlpe_4, config: hrc_planner/motion/configs/cmu_simlpe.yaml, set: {<<: *seeds, seed: 4, out_dir: runs/motion/seeds/simlpe_cmu/s4}}
  # 6. the paper-size configuration (64 channels x 6 units, 0.23 M parameters), 10 epochs
  - name: astgcn_cmu_paper
    config: hrc_planner/motion/configs/cmu_astgcn_paper.yaml
    set: {<<: *seeds, out_dir: runs/motion/astgcn_cmu_paper_e20}
  # 6b. the paper-size configuration with the main run's budget (60 epochs, about 2.2 CPU-hours)
  - name: astgcn_cmu_paper_long
    config: hrc_planner/motion/configs/cmu_astgcn_paper.yaml
    set: {<<: *long, out_dir: runs/motion/astgcn_cmu_paper_long}
  # 7. the real-time protocol (true 25 fps, true mm) for the workcell, the main run's budget
  - name: astgcn_cmu_realtime
    config: *astgcn
    set: {<<: *long, name: astgcn_cmu_realtime, data: {kind: cmu, protocol: realtime, exclude_actions: [walking_extra], val_files_per_action: 1, val_stride: 5}, out_dir: runs/motion/astgcn_cmu_realtime}
  # 8. the workcell's picking model: synthetic reaches plus real CMU arm extensions, held out by clip
  - name: astgcn_picking_real
    config: hrc_planner/motion/configs/picking_astgcn_real.yaml
