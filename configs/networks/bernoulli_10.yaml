# 10 % independent loss on every link and data topic, nothing else: the loss standard of issue 4.
name: bernoulli_10
loss: {model: bernoulli, rate: 0.10}
