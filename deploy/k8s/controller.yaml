apiVersion: apps/v1
kind: Deployment
metadata:
  name: controller
  namespace: bikvil
  labels: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: controller}
spec:
  replicas: 1
  strategy: {type: Recreate}
  selector:
    matchLabels: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: controller}
  template:
    metadata:
      labels: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: controller}
    spec:
      # the image's unprivileged user; files on the volumes belong to its group
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile: {type: RuntimeDefault}
      containers:
        - name: controller
          image: bikvil/controller:0.1.0
          imagePullPolicy: IfNotPresent
          securityContext:
            readOnlyRootFilesystem: true
            allowPrivilegeEscalation: false
            capabilities: {drop: [ALL]}
          resources:
            requests: {cpu: 500m, memory: 512Mi}
            limits: {memory: 1Gi}
          args: ["python", "-m", "bikvil_controller", "--robot", "armar6"]
          env:
            - {name: BIKVIL_SERVICE, value: controller}
            - {name: BIKVIL_ZENOH_MODE, value: client}
            # the router of this node (Service with internalTrafficPolicy Local, see router.yaml)
            - {name: BIKVIL_ZENOH_CONNECT, value: "tls/bikvil-router.bikvil.svc.cluster.local:7447"}
            # TLS with mutual authentication as controller (Secret bikvil-certs-controller, deploy/k8s/secrets.sh)
            - {name: BIKVIL_TLS_DIR, value: /certs}
            - {name: BIKVIL_DATA_DIR, value: /data}
            - {name: BIKVIL_LOG_LEVEL, value: INFO}
            - {name: MUJOCO_GL, value: egl}
            # the arms' plant (kinematic, mujoco, bridge) and the operator-heartbeat watchdog (s), as in compose
            - {name: BIKVIL_PLANT, value: kinematic}
            - {name: BIKVIL_HEARTBEAT_TIMEOUT, value: "0.08"}
          readinessProbe:
            exec: {command: ["python", "/opt/bikvil/healthcheck.py"]}
            initialDelaySeconds: 10
            periodSeconds: 10
            timeoutSeconds: 8
          livenessProbe:
            exec: {command: ["python", "/opt/bikvil/healthcheck.py"]}
            initialDelaySeconds: 60
            periodSeconds: 30
            timeoutSeconds: 8
            failureThreshold: 4
          # nothing kept: the controller's runs are on the bus (state) and in the recorder's MCAP
          volumeMounts:
            - {name: certs, mountPath: /certs, readOnly: true}
            - {name: tmp, mountPath: /tmp}
      volumes:
        - name: certs
          secret: {secretName: bikvil-certs-controller, defaultMode: 0440}
        - name: tmp
          emptyDir: {medium: Memory, sizeLimit: 256Mi}
