"""Object-set definitions (data only). See cotograsp_gym.objects once the object pipeline lands."""
