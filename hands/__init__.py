"""Hand model folders (data only). Each sub-folder is one hand; see cotograsp_gym.hands."""
