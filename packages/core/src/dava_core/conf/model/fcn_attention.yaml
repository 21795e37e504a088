# FCN Attention (DSAE; Ichiwara's SARNN): spatial-softmax keypoints, RNN, future keypoints,
# image and joints. heads = number of keypoints.
name: fcn_attention
query: null
predictor: null
conv_filters: [30, 30]
kernel_size: 3
stride: 2
heads: 4
rnn_units: 50
alpha_image: 0.1
alpha_coord: 0.0001
alpha_joint: 0.9
