# Vanilla FCN (Ito; Saito): conv encoder over the whole image, RNN, future image + joints.
name: vanilla_fcn
query: null
predictor: null
conv_filters: [30, 30]
kernel_size: 3
stride: 2
rnn_units: 50
alpha_image: 0.1
alpha_joint: 0.9
