# The tool-use demonstrations written by `dava-collect` (DESIGN, "Contracts: Dataset").
name: tooluse
path: ${paths.data_dir}/${data.name}.h5
image_height: 64
image_width: 64
batch_size: 5
num_workers: 0
max_train_episodes: null
