rule fuse_template:
    input:
        model=rules.train_descriptors.output.model,
        scenes=rules.render_single.output.scenes,
        models=rules.objects.output.models,
    output:
        points=str(P.templates_dir / "template.ply"),
        descriptors=str(P.templates_dir / "descriptors.npy"),
        summary=str(P.templates_dir / "template.json"),
        figure=report(str(P.templates_dir / "template.png"), category="5 Template"),
    params:
        fuse_template=as_dict(CFG.fuse_template),
        descriptors=as_dict(CFG.descriptors),
    log:
        str(P.logs_dir / "fuse_template.log"),
    benchmark:
        str(P.stage_benchmark("fuse_template")),
    conda:
        "../envs/shoepose.yaml"
    script:
        "../scripts/fuse_template.py"
