# Vanilla FCN (Ito; Saito): conv encoder over the whole image, LSTM, future image + joints.
# Keys = the fields of dava_baselines VanillaFCNConfig (model=) and VanillaLossConfig (loss=).
name: vanilla_fcn
conv_filters: [32, 32, 16]   # stride-2 convs; the last is the flattened map's depth
kernel_size: 3
stride: 2
feat_dim: 30
rnn_units: 50
alpha_joint: 0.9
alpha_image: 0.1
