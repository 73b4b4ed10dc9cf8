

def test_a_simulated_session_gets_the_record_a_scalar_run_gets(tmp_path):
    """The batch kernel's final Gamma and prediction-error sums give the scalar run's
    standard errors; the same session, the same record."""
    from motor_twin.batch import kernel as K
    from motor_twin.config import load_session
    from motor_twin.health import confidence as cf
    from motor_twin.health.life import record_of, run_sessions
    from motor_twin.health.record import commanded_speed, from_run
    from motor_twin.runtime.session import default_trajectory, run_session, session_cycles

    assert K.EPS_BLOCK == cf.EPS_BLOCK
    s = load_session(None, ["duration_s=2.5", "trajectory.kind=sine", "trajectory.frequency_hz=2", "motor.viscous=12"])
    tr = default_trajectory(s)
    n = session_cycles(s, tr)
    shares = cf.trajectory_shares(s, tr, n)
    names = ["mass", "viscous", "coulomb", "offset"]
    excitation = (cf.identified_flags(names, shares), cf.share_of(names, shares)) + commanded_speed(tr, n, s.period_s)
    (batch,) = run_sessions([(s, "iarc")])
    assert batch[0] == "batch"
    rb = record_of(s, "iarc", batch, "a", None, n, excitation)
    rs = from_run(s, run_session(s, "iarc"), "a", wall_s=0.0)
    for eb, es in zip(rb.estimates, rs.estimates):
        assert eb.value == pytest.approx(es.value, rel=1e-6) and eb.identified == es.identified
        assert math.isfinite(es.se) and eb.se == pytest.approx(es.se, rel=0.01)
    assert rb.e_rms_m == pytest.approx(rs.e_rms_m, rel=0.01)
