# The book's table of contents: every notebook in nbs/ (tests/test_project.py checks that none is missing).
format: jb-book
root: nbs/index
parts:
  - caption: Foundations
    chapters:
      - file: nbs/00_core
  - caption: Motion and its representation
    chapters:
      - file: nbs/01_skeleton
      - file: nbs/01a_quaternion
      - file: nbs/01b_rest_pose
      - file: nbs/01c_ik
      - file: nbs/02_representation
      - file: nbs/02a_bvh
      - file: nbs/02b_motion
      - file: nbs/02c_gltf
      - file: nbs/02d_clean_feet
      - file: nbs/02c_record
  - caption: Data
    chapters:
      - file: nbs/03_data
      - file: nbs/03_0_windows
      - file: nbs/03a_deepmimic
      - file: nbs/03b_procedural
      - file: nbs/03c0_dataset_records
      - file: nbs/03c_loaders
      - file: nbs/03d_mocap
      - file: nbs/03e_bundled
      - file: nbs/03f_body_model
      - file: nbs/03g_fixtures
      - file: nbs/03h_smplx_params
  - caption: Conditions
    chapters:
      - file: nbs/04_text
      - file: nbs/04a_audio
      - file: nbs/04b_spectral
  - caption: Tokenizers
    chapters:
      - file: nbs/05_vqvae
      - file: nbs/05d_tokenizer_training
      - file: nbs/05a_global
      - file: nbs/05b_train
      - file: nbs/05c_checkpoint
  - caption: The generator
    chapters:
      - file: nbs/06_0_kernels
      - file: nbs/06_generator
      - file: nbs/06a_generator_training
      - file: nbs/07_sampling
      - file: nbs/07a_bench
  - caption: Evaluation
    chapters:
      - file: nbs/08_metrics
      - file: nbs/08a_evaluator
      - file: nbs/08b_ablations
      - file: nbs/08c_harness
      - file: nbs/08d_controls
      - file: nbs/08e_t2m_eval
      - file: nbs/08f_parts
  - caption: Seeing motion
    chapters:
      - file: nbs/09_viewer
      - file: nbs/09a_plotting
      - file: nbs/09b_webscene
  - caption: Using dms
    chapters:
      - file: nbs/10_pipeline
      - file: nbs/10a_cli
      - file: nbs/10b_recipes
      - file: nbs/10c_stream
      - file: nbs/10d_your_data
  - caption: Scale
    chapters:
      - file: nbs/11_shards
      - file: nbs/12_house
