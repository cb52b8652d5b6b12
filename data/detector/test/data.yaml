path: /work/main/data/detector/test
train: images/train
val: images/val
names:
  0: person
nc: 1
