"""The learning algorithm: vectorised PPO (:mod:`.ppo`) computing in numpy on torch-owned parameters.

* :mod:`.ppo` - the learner and its rollout; :mod:`.actor_critic` - the networks;
* :mod:`.hooks` - what a method may change in PPO (:class:`~.hooks.MethodHooks`);
* :mod:`.ppo_loss`, :mod:`.gradient_steps` - the loss and how it becomes gradients;
* :mod:`.mlp`, :mod:`.adam`, :mod:`.normalization` - the numpy network, optimiser and scalers;
* :mod:`.critic_process` - the critic's half of each update on a second core (the same numbers);
* :mod:`.ppo_config` - PPO's settings; :mod:`.settings`, :mod:`.lazy_exports` - helpers every floor uses.

The lowest floor of :mod:`agents`: nothing here imports the methods, runs or commands.
"""
