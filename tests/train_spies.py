"""Spies on a real `Trainer.iterate()` for the tests: what the rollout produced, the rewards the learners were
given after scaling, and the batch each learner's update received, recorded into a dict."""


def spy_on_iteration(trainer, seen: dict, batch_keys=("agent_batch", "adversary_batch"), after_collect=None) -> None:
    """From now on `trainer`'s iterations record `seen["collected"]` (collect's return value), `seen["scaled"]`
    (the scaled rewards) and each learner's update batch under `batch_keys` (agent's, adversaries'). An
    `after_collect(collected)`, when given, runs on each rollout before the update changes the networks."""
    collect, scale = trainer.collect, trainer.reward_scaler.scale

    def spy_collect():
        seen["collected"] = collect()
        if after_collect is not None:
            after_collect(seen["collected"])
        return seen["collected"]

    def spy_scale(rewards, dones):
        seen["scaled"] = scale(rewards, dones)
        return seen["scaled"]

    def spy_update(name, update):
        def wrapped(batch):
            seen[name] = batch
            return update(batch)
        return wrapped

    trainer.collect, trainer.reward_scaler.scale = spy_collect, spy_scale
    trainer.agent.update = spy_update(batch_keys[0], trainer.agent.update)
    trainer.adversaries.update = spy_update(batch_keys[1], trainer.adversaries.update)
