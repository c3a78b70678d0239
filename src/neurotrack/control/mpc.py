class Mpc:  # temporary stand-in until the MPC branch lands (untracked)
    def reset(self, scenario): raise NotImplementedError
    def command(self, t, estimate, reference): raise NotImplementedError
