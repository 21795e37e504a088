# FCN Attention (DSAE; Ichiwara's SARNN): spatial-softmax keypoints, LSTM, future keypoints,
# image and joints. Keys = the fields of dava_baselines FCNAttentionConfig (model=) and
# AttentionLossConfig (loss=). heads = number of keypoints.
name: fcn_attention
conv_filters: [16, 32]   # hidden channels of the key and feature FCNs
kernel_size: 3
strides: [2, 1, 1]       # one per conv layer, then the keypoint layer
heads: 4
rnn_units: 160
temperature: 0.0001
heatmap_size: 0.1
alpha_joint: 0.9
alpha_image: 0.1
alpha_coord: 0.1
stop_target_grad: false
