path: /work/main/data/detector/val
train: images/train
names:
  0: person
nc: 1
