# Absolute paths; ${dava_home:} is $DAVA_HOME or the repository root.
root: ${dava_home:}
data_dir: ${paths.root}/data
output_dir: ${hydra:runtime.output_dir}
reports_dir: ${paths.root}/reports
