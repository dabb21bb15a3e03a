import model


def test_kr270_has_specs_eighteen_parameters_in_order():
    robot = model.load_robot("kr270")
    assert robot.parameter_names == tuple(
        "px1 py1 phix1 dq2 px2 phix2 phiz2 dq3 px3 pz3 phiz3 dq4 py4 pz4 phiz4 dq5 pz5 phiz5".split()
    )
