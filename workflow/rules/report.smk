rule report:
    input:
        objects=rules.objects.output,
        single=rules.render_single.output,
        clutter=rules.render_clutter.output,
        maskrcnn=rules.eval_maskrcnn.output,
        slic=rules.optimize_slic.output,
        descriptors=rules.eval_descriptors.output,
        descriptor_training=rules.train_descriptors.output,
        maskrcnn_training=rules.train_maskrcnn.output,
        template=rules.fuse_template.output,
        poses=rules.evaluate_poses.output,
    output:
        report=report(str(P.report_html), category="0 Report"),
    log:
        str(P.logs_dir / "report.log"),
    benchmark:
        str(P.stage_benchmark("report")),
    conda:
        "../envs/shoepose.yaml"
    script:
        "../scripts/report.py"
