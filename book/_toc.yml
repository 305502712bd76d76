format: jb-book
root: intro
chapters:
  - file: course/syllabus
    sections:
      - file: course/teacher_notes
  - file: notebooks/00_overview
  - file: notebooks/01_scenes
  - file: notebooks/02_sample_town
    sections:
      - file: town_lab
  - file: notebooks/03_polylines
  - file: notebooks/04_multi_granular_map
  - file: notebooks/05_lidar_voxel_pooling
  - file: notebooks/05b_lidar_extractor
  - file: notebooks/06_motion_aware_context_search
  - file: notebooks/07_local_attention_encoder
  - file: notebooks/08_intention_goals_decoder
  - file: notebooks/09_gmm_losses_nms
  - file: notebooks/09b_held_out
  - file: notebooks/10_metrics
  - file: notebooks/11_ablation
  - file: notebooks/12_qualitative
  - file: one_page
  - file: results/index
    sections:
      - file: results/laptop/results
      - file: results/quick/results
      - file: results/laptop-seed0/results
      - file: results/laptop-baseline-kinematic/README
        sections:
          - file: results/laptop-baseline-kinematic/results
      - file: results/laptop-kinematic-seed0/README
        sections:
          - file: results/laptop-kinematic-seed0/results
      - file: results/quick-kinematic/README
        sections:
          - file: results/quick-kinematic/results
      - file: results/lidar-control/README
        sections:
          - file: results/lidar-control/p1/results
          - file: results/lidar-control/p0/results
          - file: results/lidar-control/p1-lidar-at-agent/results
          - file: results/lidar-control/p1-kinematic/results
          - file: results/lidar-control/p0-kinematic/results
          - file: results/lidar-control/p1-kinematic-scaled/results
          - file: results/lidar-control/p1-16-epochs/results
          - file: results/lidar-control/p0-16-epochs/results
  - file: deviations
  - file: reference
  - file: womd_metrics
  - file: womd_lidar
  - file: glossary
