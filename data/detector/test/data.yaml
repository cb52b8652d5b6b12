path: /work/main/data/detector/test
train: images/train
names:
  0: person
nc: 1
