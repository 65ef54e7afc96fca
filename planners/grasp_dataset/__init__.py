"""Grasp datasets the learned baselines train on (simulation-filtered ``dfc`` grasps on the
``training`` object set): the file format (:mod:`.dataset`) and how a dataset is made
(:mod:`.generate`)."""
